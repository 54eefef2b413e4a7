#include "eval/eval_command.h"

#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <memory>
#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "eval/plots.h"

namespace ratslam::eval::cmd {
namespace {

struct PlotArgs {
  std::string kind;
  std::vector<std::string> inputs;
  std::string out;
  std::vector<std::string> labels;
  int shift = 4;
};

int PlotCommand(const PlotArgs& args) {
  std::vector<std::string> words;
  namespace fs = std::filesystem;
  if (args.kind == "trajectory") {
    if (args.inputs.size() != 1) return Fail(absl::InvalidArgumentError("plot trajectory takes one run folder"));
    const fs::path run = args.inputs[0];
    if (!fs::exists(run / "aligned.csv")) {
      // A multi-seed run (--odometry-seeds) keeps each run in seed-N/: each is plotted.
      std::vector<fs::path> seeds;
      std::error_code ec;
      for (const fs::directory_entry& entry : fs::directory_iterator(run, ec)) {
        if (entry.path().filename().string().rfind("seed-", 0) == 0 && fs::exists(entry.path() / "aligned.csv")) {
          seeds.push_back(entry.path());
        }
      }
      if (seeds.empty() || !args.out.empty()) {
        return Fail(absl::NotFoundError(absl::StrCat(
            (run / "aligned.csv").string(), " is missing: give the folder `ratslam-eval run --out` wrote",
            seeds.empty() ? "" : absl::StrCat(" (this one holds ", seeds.size(), " seed-N/ runs: name one of them)"))));
      }
      std::sort(seeds.begin(), seeds.end());
      for (const fs::path& seed : seeds) {
        if (absl::Status s = eval::RunPlotScript({"trajectory", seed.string(), (seed / "trajectory.png").string()});
            !s.ok()) {
          return Fail(s, 1);
        }
        std::printf("wrote %s\n", (seed / "trajectory.png").string().c_str());
      }
      return 0;
    }
    words = {"trajectory", run.string(), args.out.empty() ? (run / "trajectory.png").string() : args.out};
  } else if (args.kind == "sweep") {
    if (args.inputs.size() != 1) return Fail(absl::InvalidArgumentError("plot sweep takes one sweep folder"));
    const fs::path sweep = args.inputs[0];
    if (!fs::exists(sweep / "sweep.csv")) {
      return Fail(absl::NotFoundError(absl::StrCat((sweep / "sweep.csv").string(),
                                                   " is missing: give the folder `ratslam-eval sweep --out` wrote")));
    }
    words = {"sweep", (sweep / "sweep.csv").string(), args.out.empty() ? sweep.string() : args.out, "--shift",
             std::to_string(args.shift)};
    // The point where adaptive thresholds end, as the sweep's own figures mark it.
    if (fs::exists(sweep / "adaptive.json")) {
      words.insert(words.end(), {"--adaptive", (sweep / "adaptive.json").string()});
    }
  } else if (args.kind == "clusters") {
    if (args.out.empty()) return Fail(absl::InvalidArgumentError("plot clusters needs --out FILE.png"));
    words = {"clusters", args.out};
    words.insert(words.end(), args.inputs.begin(), args.inputs.end());
    if (!args.labels.empty()) {
      words.push_back("--labels");
      words.insert(words.end(), args.labels.begin(), args.labels.end());
    }
  } else {  // picture
    if (args.inputs.size() != 1 || args.out.empty()) {
      return Fail(absl::InvalidArgumentError("plot picture takes one points CSV (clusters --points) and --out"));
    }
    words = {"picture", args.inputs[0], args.out};
  }
  if (absl::Status s = eval::RunPlotScript(words); !s.ok()) return Fail(s, 1);
  return 0;
}

}  // namespace

Command AddPlotCommand(CLI::App& app) {
  auto args_ptr = std::make_shared<PlotArgs>();
  PlotArgs& args = *args_ptr;
  CLI::App* plot_cmd = app.add_subcommand("plot", "figures from what run, sweep and clusters wrote");
  plot_cmd
      ->add_option("kind", args.kind, "trajectory (Fig. 5), sweep (Figs. 3-4), clusters (Figs. 6-7), picture (Fig. 2)")
      ->required()
      ->check(CLI::IsMember({"trajectory", "sweep", "clusters", "picture"}));
  plot_cmd->add_option("inputs", args.inputs, "run folder, sweep folder, clusters.csv files, or a points CSV")
      ->required();
  plot_cmd->add_option("--out", args.out, "the PNG to write (default: beside the input)");
  plot_cmd->add_option("--labels", args.labels, "clusters: a label per CSV");
  plot_cmd->add_option("--shift", args.shift, "sweep: steps below the diagonal for Fig. 4")->check(CLI::PositiveNumber);
  return {plot_cmd, [args_ptr] { return PlotCommand(*args_ptr); }};
}

}  // namespace ratslam::eval::cmd
