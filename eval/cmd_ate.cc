#include "eval/eval_command.h"

#include <cstdio>
#include <memory>
#include <string>
#include <utility>

#include "dataset/trajectory_io.h"

namespace ratslam::eval::cmd {
namespace {

struct AteArgs {
  std::string gt;
  std::string est;
  std::string format;  // empty: detect
  std::string align = "se3";
  double max_dt = 0.02;
  double offset = 0;
  bool json = false;
};

absl::StatusOr<dataset::Trajectory> ReadTrajectory(const std::string& path, const std::string& format) {
  dataset::TrajectoryFormat f;
  if (format.empty()) {
    absl::StatusOr<dataset::TrajectoryFormat> detected = dataset::DetectTrajectoryFormat(path);
    if (!detected.ok()) return detected.status();
    f = *detected;
  } else {
    f = format == "kitti" ? dataset::TrajectoryFormat::kKitti : dataset::TrajectoryFormat::kTum;
  }
  return f == dataset::TrajectoryFormat::kKitti ? dataset::ReadKittiTrajectory(path) : dataset::ReadTumTrajectory(path);
}

int Ate(const AteArgs& args) {
  absl::StatusOr<dataset::Trajectory> gt = ReadTrajectory(args.gt, args.format);
  absl::StatusOr<dataset::Trajectory> est = gt.ok() ? ReadTrajectory(args.est, args.format) : gt;
  if (!gt.ok() || !est.ok()) {
    std::fprintf(stderr, "ratslam-eval ate: %s\n", std::string((gt.ok() ? est : gt).status().message()).c_str());
    return 2;
  }
  for (const auto& [path, trajectory] : {std::pair{&args.gt, &*gt}, std::pair{&args.est, &*est}}) {
    if (trajectory->repeated_stamps > 0) {
      std::fprintf(stderr, "ratslam-eval ate: %s: %zu repeated timestamps; the later line of each was kept\n",
                   path->c_str(), trajectory->repeated_stamps);
    }
  }
  eval::AteOptions options;
  options.alignment = args.align == "none"   ? eval::Alignment::kNone
                      : args.align == "sim3" ? eval::Alignment::kSim3
                                             : eval::Alignment::kSe3;
  options.max_dt = args.max_dt;
  options.offset = args.offset;
  absl::StatusOr<eval::AteResult> ate = eval::ComputeAte(*gt, *est, options);
  if (!ate.ok()) {
    std::fprintf(stderr, "ratslam-eval ate: %s\n", std::string(ate.status().message()).c_str());
    return 1;
  }
  const bool by_time = !gt->stamps.empty() && !est->stamps.empty();
  if (args.json) {
    std::printf(
        "{\"n\": %zu, \"rmse\": %.12g, \"mean\": %.12g, \"median\": %.12g, \"std\": %.12g, \"min\": %.12g, "
        "\"max\": %.12g, \"sse\": %.12g, \"scale\": %.12g, \"align\": \"%s\", \"association\": \"%s\", "
        "\"max_dt\": %.9g, \"gt_poses\": %zu, \"est_poses\": %zu}\n",
        ate->n, ate->rmse, ate->mean, ate->median, ate->std, ate->min, ate->max, ate->sse, ate->scale,
        args.align.c_str(), by_time ? "time" : "index", args.max_dt, gt->size(), est->size());
    return 0;
  }
  std::printf("absolute trajectory error, translation (m)\n");
  std::printf("  pairs   %zu of %zu ground-truth and %zu estimated poses, by %s\n", ate->n, gt->size(), est->size(),
              by_time ? "timestamp" : "index");
  std::printf("  align   %s", args.align.c_str());
  if (options.alignment == eval::Alignment::kSim3) std::printf(" (scale %.6g)", ate->scale);
  std::printf("\n  rmse    %.6g\n  mean    %.6g\n  median  %.6g\n  std     %.6g\n  min     %.6g\n  max     %.6g\n",
              ate->rmse, ate->mean, ate->median, ate->std, ate->min, ate->max);
  return 0;
}

}  // namespace

Command AddAteCommand(CLI::App& app) {
  auto args_ptr = std::make_shared<AteArgs>();
  AteArgs& args = *args_ptr;
  CLI::App* ate_cmd = app.add_subcommand("ate", "absolute trajectory error of an estimate against ground truth");
  ate_cmd->add_option("--gt", args.gt, "ground-truth trajectory (TUM or KITTI format)")
      ->required()
      ->check(CLI::ExistingFile);
  ate_cmd->add_option("--est", args.est, "estimated trajectory (same format)")->required()->check(CLI::ExistingFile);
  ate_cmd->add_option("--format", args.format, "kitti or tum (default: from the number of columns)")
      ->check(CLI::IsMember({"kitti", "tum"}));
  ate_cmd->add_option("--align", args.align, "se3, sim3 (monocular scale) or none")
      ->check(CLI::IsMember({"se3", "sim3", "none"}));
  ate_cmd->add_option("--max-dt", args.max_dt, "largest timestamp difference of a TUM pair, s (evo uses 0.01)")
      ->check(CLI::PositiveNumber);
  ate_cmd->add_option("--offset", args.offset, "seconds added to the estimate's timestamps");
  ate_cmd->add_flag("--json", args.json, "print one JSON object instead of the table");
  return {ate_cmd, [args_ptr] { return Ate(*args_ptr); }};
}

}  // namespace ratslam::eval::cmd
