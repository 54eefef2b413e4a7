#include "eval/eval_command.h"

#include <cstdio>
#include <memory>
#include <string>

#include "absl/strings/str_cat.h"
#include "core/adaptive_thresholds.h"
#include "dataset/dataset.h"
#include "eval/recognition.h"

namespace ratslam::eval::cmd {
namespace {

struct RecognitionArgs {
  cli::DatasetArgs dataset;
  std::string revisit;  // read with the route's dataset options
  ConfigArgs config;
  int tolerance = 5;
  RecognitionOptions recognition;
  bool json = false;
  bool quiet = false;
};

int RecognitionCommand(const RecognitionArgs& args) {
  absl::StatusOr<RatSlamOptions> options = LoadConfig(args.config);
  if (!options.ok()) return Fail(options.status());
  absl::StatusOr<std::unique_ptr<dataset::Dataset>> route = cli::OpenDatasetFromArgs(args.dataset);
  if (!route.ok()) return Fail(route.status());
  std::unique_ptr<dataset::Dataset> revisit;
  if (!args.revisit.empty()) {
    cli::DatasetArgs revisit_args = args.dataset;  // the route's options, another folder
    revisit_args.path = args.revisit;
    absl::StatusOr<std::unique_ptr<dataset::Dataset>> opened = cli::OpenDatasetFromArgs(revisit_args);
    if (!opened.ok()) return Fail(opened.status());
    revisit = std::move(*opened);
  }
  absl::StatusOr<eval::RecognitionReport> report =
      eval::MeasureRecognition(*options, **route, revisit.get(), args.recognition, args.tolerance, !args.quiet);
  if (!report.ok()) return Fail(report.status(), 1);
  if (args.json) {
    std::printf("%s\n", eval::RecognitionJson(*report).c_str());
    return 0;
  }
  auto percent = [](size_t part, size_t whole) { return whole == 0 ? 0.0 : 100.0 * part / whole; };
  auto shares = [&](const char* what, const eval::RecognitionShares& s) {
    std::printf(
        "  %-22s found %5.1f%% (%5.1f%% of them right), ambiguous %5.1f%% (nearest right %5.1f%%), "
        "not found %5.1f%% (%zu frames)\n",
        what, percent(s.found, s.frames), percent(s.found_right, s.found), percent(s.ambiguous, s.frames),
        percent(s.ambiguous_right, s.ambiguous), percent(s.not_found, s.frames), s.frames);
  };
  std::printf("ratslam-eval recognition: %s%s\n", (*route)->description().c_str(),
              revisit ? absl::StrCat("; revisit ", revisit->description()).c_str() : "");
  std::printf("  landmarks              %zu; %s\n", report->landmarks,
              DescribeThresholds(report->thresholds, report->adaptive_thresholds, 0).c_str());
  shares("own route, one image", report->own_route);
  if (report->has_revisit) {
    shares("revisit, one image", report->revisit);
    std::printf("  %-22s matched to the route's landmarks %5.1f%% of frames, right %5.1f%% of those (%zu frames)\n",
                "revisit, mapped on", percent(report->revisit_matched_to_route, report->revisit_frames),
                percent(report->revisit_matched_right, report->revisit_matched_to_route), report->revisit_frames);
  }
  std::printf("  (right: a landmark one of the route's frames had within %d frames of the place)\n", args.tolerance);
  return 0;
}

}  // namespace

Command AddRecognitionCommand(CLI::App& app) {
  auto args_ptr = std::make_shared<RecognitionArgs>();
  RecognitionArgs& args = *args_ptr;
  CLI::App* recognition_cmd =
      app.add_subcommand("recognition", "how often one image of a route, or of a revisit of its places, is recognised");
  cli::AddDatasetOptions(recognition_cmd, args.dataset);
  AddConfigOptions(recognition_cmd, args.config);
  recognition_cmd
      ->add_option("--revisit", args.revisit,
                   "the same places again, frame i at frame i's place (Nordland's other season)")
      ->check(CLI::ExistingPath);
  recognition_cmd->add_option("--tolerance", args.tolerance, "frames either side that count as the place")
      ->check(CLI::Range(0, 1000));
  recognition_cmd
      ->add_option("--rival-ratio", args.recognition.rival_ratio,
                   "ambiguous when the nearest is farther than this times another place's landmark")
      ->check(CLI::Range(0.01, 1.0));
  recognition_cmd->add_flag("--json", args.json, "print one JSON object instead of the table");
  recognition_cmd->add_flag("--quiet", args.quiet, "no progress output");
  return {recognition_cmd, [args_ptr] {
            // An OpenRatSLAM INI names its bag topics' root ([general] topic_root).
            args_ptr->dataset.config_path = args_ptr->config.path;
            return RecognitionCommand(*args_ptr);
          }};
}

}  // namespace ratslam::eval::cmd
