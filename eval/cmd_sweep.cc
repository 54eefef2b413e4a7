#include "eval/eval_command.h"

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <memory>
#include <string>
#include <vector>

#include "absl/strings/str_cat.h"
#include "absl/strings/str_format.h"
#include "core/adaptive_thresholds.h"
#include "dataset/dataset.h"
#include "eval/offline_run.h"
#include "nlohmann/json.hpp"

namespace ratslam::eval::cmd {
namespace {

struct SweepArgs {
  cli::DatasetArgs dataset;
  ConfigArgs config;
  std::string s_c = "0.02:0.12:0.01";
  std::string s_m = "0.02:0.12:0.01";
  std::string align = "se3";
  std::string out;
  int threads = 0;
  bool adaptive = false;
  bool quiet = false;
};

int Sweep(const SweepArgs& args) {
  absl::StatusOr<RatSlamOptions> options = LoadConfig(args.config);
  if (!options.ok()) return Fail(options.status());
  absl::StatusOr<std::vector<double>> s_c = eval::ParseRange(args.s_c);
  if (!s_c.ok()) return Fail(absl::InvalidArgumentError(absl::StrCat("--sc: ", s_c.status().message())));
  absl::StatusOr<std::vector<double>> s_m = eval::ParseRange(args.s_m);
  if (!s_m.ok()) return Fail(absl::InvalidArgumentError(absl::StrCat("--sm: ", s_m.status().message())));
  auto seed_runs = SeedRuns(args.dataset);
  if (!seed_runs.ok()) return Fail(seed_runs.status());
  const auto& [odometry_runs, seeds] = *seed_runs;
  absl::StatusOr<std::unique_ptr<dataset::Dataset>> dataset = cli::OpenDatasetFromArgs(args.dataset);
  if (!dataset.ok()) return Fail(dataset.status());
  std::printf("ratslam-eval sweep: %s%s\n", (*dataset)->description().c_str(),
              seeds.empty() ? "" : absl::StrCat(", odometry seeds ", args.dataset.seeds).c_str());
  absl::StatusOr<eval::CachedFrames> frames = eval::CacheFrames(*options, **dataset, !args.quiet);
  if (!frames.ok()) return Fail(frames.status(), 1);
  eval::SweepOptions sweep;
  sweep.s_c = *s_c;
  sweep.s_m = *s_m;
  sweep.odometry_runs = odometry_runs;
  sweep.alignment = AlignmentFromName(args.align);
  sweep.threads = args.threads;
  sweep.progress = !args.quiet;
  absl::StatusOr<std::vector<eval::SweepPoint>> points = eval::RunSweep(*options, *frames, sweep);
  if (!points.ok()) return Fail(points.status(), 1);
  std::error_code error;
  std::filesystem::create_directories(args.out, error);
  const std::filesystem::path out(args.out);
  const std::string csv = (out / "sweep.csv").string();
  if (absl::Status s = eval::WriteSweepCsv(*points, csv); !s.ok()) return Fail(s, 1);
  if (absl::Status s = eval::WriteSweepRunsCsv(*points, seeds, (out / "sweep_runs.csv").string()); !s.ok()) {
    return Fail(s, 1);
  }
  const bool repeated = sweep.odometry_runs.size() > 1;
  std::printf("%8s %8s %10s %12s %18s %10s\n", "s_c", "s_m", "landmarks", "map bytes",
              repeated ? "ATE mean (+- std)" : "ATE mean", "ATE max");
  for (const eval::SweepPoint& p : *points) {
    const eval::RunSummary& r = p.runs.front();
    const eval::Spread ate = eval::SpreadOf(p.runs, eval::OnlineAteMean);
    std::printf("%8.4g %8.4g %10zu %12zu %18s %10.3f%s\n", p.s_c, p.s_m, r.landmarks, r.map_bytes,
                repeated ? MeanStd(ate).c_str() : absl::StrFormat("%.3f", ate.mean).c_str(),
                eval::SpreadOf(p.runs, eval::OnlineAteMax).mean, p.s_c == p.s_m ? "  (one threshold)" : "");
  }
  std::vector<std::string> plot = {"sweep", csv, args.out};
  if (args.adaptive) {
    // Where the adaptive mode lands on the same frames, to mark on the sweep's figures.
    absl::StatusOr<std::vector<eval::RepeatedRun>> repeated_runs = eval::RunRepeated(
        eval::WithAdaptiveThresholds(*options), *frames, sweep.odometry_runs, sweep.alignment, args.threads);
    if (!repeated_runs.ok()) return Fail(repeated_runs.status(), 1);
    std::vector<eval::RunSummary> runs;
    for (const eval::RepeatedRun& run : *repeated_runs) runs.push_back(run.summary);
    const eval::RunSummary& r = runs.front();
    const eval::Spread ate = eval::SpreadOf(runs, eval::OnlineAteMean),
                       map_ate = eval::SpreadOf(runs, eval::MapAteMean);
    const std::string path = (out / "adaptive.json").string();
    std::ofstream json(path);
    json << nlohmann::json{{"s_c", r.final_thresholds.create},
                           {"s_m", r.final_thresholds.recognize},
                           {"landmarks", r.landmarks},
                           {"runs", runs.size()},
                           {"ate_mean", ate.mean},
                           {"ate_mean_std", ate.std},
                           {"map_ate_mean", map_ate.mean},
                           {"map_ate_mean_std", map_ate.std}}
                .dump(2)
         << "\n";
    if (!json.flush()) return Fail(absl::DataLossError(absl::StrCat("writing ", path, " failed")), 1);
    std::printf("%8.4g %8.4g %10zu %12zu %18s %10.3f  (adaptive, where it ends; %s)\n", r.final_thresholds.create,
                r.final_thresholds.recognize, r.landmarks, r.map_bytes,
                repeated ? MeanStd(ate).c_str() : absl::StrFormat("%.3f", ate.mean).c_str(),
                eval::SpreadOf(runs, eval::OnlineAteMax).mean, path.c_str());
    plot.insert(plot.end(), {"--adaptive", path});
  }
  Plot(plot, "sweep figures");
  std::printf("wrote %s and its figures (%zu pairs x %zu runs)\n", csv.c_str(), points->size(),
              points->front().runs.size());
  return 0;
}

}  // namespace

Command AddSweepCommand(CLI::App& app) {
  auto args_ptr = std::make_shared<SweepArgs>();
  SweepArgs& args = *args_ptr;
  CLI::App* sweep_cmd =
      app.add_subcommand("sweep", "run every (s_c, s_m) pair with s_m <= s_c over a dataset (Figs. 3-4)");
  cli::AddDatasetOptions(sweep_cmd, args.dataset);
  sweep_cmd->add_option("--config", args.config.path, "options file; its thresholds are replaced")
      ->check(CLI::ExistingFile);
  sweep_cmd->add_option("--sc", args.s_c, "creation thresholds, A:B:STEP or one value");
  sweep_cmd->add_option("--sm", args.s_m, "recognition thresholds, A:B:STEP or one value");
  sweep_cmd->add_option("--align", args.align, "ATE alignment: se3, sim3 or none")
      ->check(CLI::IsMember({"se3", "sim3", "none"}));
  sweep_cmd->add_option("--out", args.out, "write sweep.csv here")->required();
  sweep_cmd->add_option("--threads", args.threads, "worker threads (0: every core)")->check(CLI::NonNegativeNumber);
  sweep_cmd->add_flag("--adaptive", args.adaptive,
                      "also run the config with adaptive thresholds and mark where they end (adaptive.json)");
  cli::AddSeedOptions(sweep_cmd, args.dataset);
  sweep_cmd->add_flag("--quiet", args.quiet, "no progress output");
  return {sweep_cmd, [args_ptr] {
            // An OpenRatSLAM INI names its bag topics' root ([general] topic_root).
            args_ptr->dataset.config_path = args_ptr->config.path;
            return Sweep(*args_ptr);
          }};
}

}  // namespace ratslam::eval::cmd
