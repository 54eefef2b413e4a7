// ratslam-eval: runs the engine offline and evaluates what it built.
//
//   ratslam-eval run [--dataset PATH [--dataset-format F] [--odometry SOURCE]] [--config FILE]
//                    [--out DIR] [--every N]
//   ratslam-eval ate --gt FILE --est FILE [--format kitti|tum] [--align se3|sim3|none]
//                    [--max-dt S] [--offset S] [--json]
//
// `run` drives the engine over a dataset (by default the built-in simulated loop route,
// eval/sim.h), printing poses or a progress bar as it goes and, at the end, the map's
// statistics and its error against the ground truth next to plain dead reckoning.
#include <chrono>
#include <functional>
#include <cmath>
#include <cstdio>
#include <string>
#include <vector>

#include "CLI/CLI.hpp"
#include "core/angles.h"
#include "core/engine.h"
#include "core/options.h"
#include "eval/ate.h"
#include "eval/dataset.h"
#include "eval/offline_run.h"
#include "nlohmann/json.hpp"
#include "eval/sim.h"

namespace ratslam {
namespace {

struct RunArgs {
  std::string config;
  std::string dataset;  // empty: the built-in simulated loop
  std::string dataset_format = "auto";
  std::string camera = "image_0";
  std::string odometry = "auto";
  eval::OdometryNoise noise;
  size_t first = 0, step = 1, count = 0;
  double rate_hz = 0;
  std::string align = "se3";
  std::string out;
  int every = 50;
  bool quiet = false;
  // The built-in simulated loop, whose odometry noise defaults differ (`noise_given`
  // says which noise options the user set).
  int laps = 2;
  uint64_t seed = 7;
  std::function<bool(const char*)> noise_given = [](const char*) { return false; };
};

void PrintAte(const char* name, const std::optional<eval::AteResult>& e) {
  if (!e) return;
  std::printf("    %-28s rmse %7.3f  mean %7.3f  median %7.3f  max %7.3f  (%zu poses)\n", name, e->rmse, e->mean,
              e->median, e->max, e->n);
}

eval::Alignment AlignmentFromName(const std::string& name) {
  return name == "none" ? eval::Alignment::kNone : name == "sim3" ? eval::Alignment::kSim3 : eval::Alignment::kSe3;
}

int Run(const RunArgs& args) {
  RatSlamOptions options;
  if (!args.config.empty()) {
    absl::StatusOr<RatSlamOptions> loaded = LoadOptionsFile(args.config);
    if (!loaded.ok()) {
      std::fprintf(stderr, "ratslam-eval: %s\n", std::string(loaded.status().message()).c_str());
      return 2;
    }
    options = *loaded;
  }
  absl::StatusOr<std::unique_ptr<Engine>> engine = Engine::Create(options);
  if (!engine.ok()) {
    std::fprintf(stderr, "ratslam-eval: %s\n", std::string(engine.status().message()).c_str());
    return 2;
  }

  std::unique_ptr<eval::Dataset> dataset;
  if (args.dataset.empty()) {
    sim::LoopSequenceOptions sequence;
    sequence.seed = args.seed;
    sequence.laps = args.laps;
    sequence.noise.rot_bias = args.noise_given("--rot-bias") ? args.noise.rot_bias : 0.01;
    sequence.noise.trans_sigma = args.noise_given("--trans-sigma") ? args.noise.trans_sigma : 0.05;
    sequence.noise.rot_sigma = args.noise_given("--rot-sigma") ? args.noise.rot_sigma : 0.01;
    sequence.noise.trans_scale = args.noise.trans_scale;
    sequence.noise.seed = args.noise.seed;
    dataset = sim::MakeLoopDataset(sequence);
  } else {
    eval::DatasetOptions d;
    absl::StatusOr<eval::DatasetFormat> format = eval::ParseDatasetFormat(args.dataset_format);
    absl::StatusOr<eval::OdometrySource> source = eval::ParseOdometrySource(args.odometry);
    if (!format.ok() || !source.ok()) {
      std::fprintf(stderr, "ratslam-eval: %s\n",
                   std::string((format.ok() ? source.status() : format.status()).message()).c_str());
      return 2;
    }
    d.format = *format;
    d.odometry = *source;
    d.kitti_camera = args.camera;
    d.noise = args.noise;
    d.first = args.first;
    d.step = args.step;
    d.count = args.count;
    d.rate_hz = args.rate_hz;
    absl::StatusOr<std::unique_ptr<eval::Dataset>> opened = eval::OpenDataset(args.dataset, d);
    if (!opened.ok()) {
      std::fprintf(stderr, "ratslam-eval: %s\n", std::string(opened.status().message()).c_str());
      return 2;
    }
    dataset = std::move(*opened);
  }
  if (dataset->camera_fov_deg() &&
      std::fabs(*dataset->camera_fov_deg() - options.visual_odometry().camera_fov_deg()) > 2 &&
      dataset->odometry().empty()) {
    std::fprintf(stderr,
                 "ratslam-eval: note: the calibration gives a %.1f degree field of view, the config's "
                 "visual_odometry.camera_fov_deg is %.1f\n",
                 *dataset->camera_fov_deg(), options.visual_odometry().camera_fov_deg());
  }

  std::printf("ratslam-eval run: %s\n", dataset->description().c_str());
  if (args.every > 0) {
    std::printf("%7s %9s %9s %9s %7s  %-8s %6s %7s  %6s %-8s %s\n", "frame", "t", "x", "y", "theta", "landmark",
                "id", "d", "exp", "action", "loops");
  }
  std::unique_ptr<Map> map = (*engine)->NewMap();
  Agent agent = (*engine)->NewAgent();
  size_t loops = 0;
  eval::RunOptions run_options;
  run_options.progress = !args.quiet && args.every == 0;
  run_options.on_frame = [&](const eval::FrameRecord& f) {
    loops += f.result.loop_closure;
    if (args.every <= 0 || f.index % static_cast<size_t>(args.every) != 0) return;
    const FrameResult& r = f.result;
    std::printf("%7zu %9.2f %9.3f %9.3f %7.3f  %-8s %6d %7.4f  %6d %-8s %zu\n", f.index, f.timestamp, r.pose.x,
                r.pose.y, r.pose.theta, LandmarkKindName(r.landmark.kind),
                r.landmark.id == kNoId ? -1 : static_cast<int>(r.landmark.id),
                std::isfinite(r.landmark.distance) ? r.landmark.distance : -1.0,
                r.experience_id ? static_cast<int>(*r.experience_id) : -1, ExperienceActionName(r.action), loops);
  };
  absl::StatusOr<eval::RunResult> run = eval::RunDataset(**engine, *map, agent, *dataset, run_options);
  if (!run.ok()) {
    std::fprintf(stderr, "ratslam-eval: %s\n", std::string(run.status().message()).c_str());
    return 1;
  }
  const eval::RunSummary summary = eval::Summarise(*map, *run, AlignmentFromName(args.align));

  std::printf("\nmap statistics\n");
  std::printf("  frames          %zu (%.0f frames/s in the engine, %.1f s in all)\n", summary.frames,
              summary.frames / std::max(summary.engine_seconds, 1e-9), summary.wall_seconds);
  std::printf("  landmarks       %zu (frames: %zu created, %zu matched, %zu with no landmark)\n", summary.landmarks,
              summary.frames_created, summary.frames_matched, summary.frames_without_landmark);
  std::printf("  experiences     %zu\n", summary.experiences);
  std::printf("  links           %zu (%zu frames closed a loop)\n", summary.links, summary.loop_closures);
  std::printf("  map size        %zu bytes exported (%zu of templates, %zu of graph in memory)\n", summary.map_bytes,
              summary.template_bytes, summary.graph_bytes);
  if (summary.ate) {
    std::printf("  position error against ground truth after %s alignment (m)\n", args.align.c_str());
    PrintAte("final map (experiences)", summary.map_ate);
    PrintAte("poses as reported online", summary.ate);
    PrintAte("odometry alone", summary.odometry_ate);
  }
  if (!args.out.empty()) {
    nlohmann::json extra = {{"dataset", dataset->description()},
                            {"config", args.config.empty() ? "defaults" : args.config},
                            {"align", args.align}};
    if (absl::Status s = eval::WriteRun(args.out, *run, summary, extra.dump()); !s.ok()) {
      std::fprintf(stderr, "ratslam-eval: %s\n", std::string(s.message()).c_str());
      return 1;
    }
    std::printf("  results in      %s (trajectory.tum, trajectory.kitti, frames.csv, summary.json)\n", args.out.c_str());
  }
  return 0;
}

struct AteArgs {
  std::string gt;
  std::string est;
  std::string format;  // empty: detect
  std::string align = "se3";
  double max_dt = 0.02;
  double offset = 0;
  bool json = false;
};

absl::StatusOr<eval::Trajectory> ReadTrajectory(const std::string& path, const std::string& format) {
  eval::TrajectoryFormat f;
  if (format.empty()) {
    absl::StatusOr<eval::TrajectoryFormat> detected = eval::DetectTrajectoryFormat(path);
    if (!detected.ok()) return detected.status();
    f = *detected;
  } else {
    f = format == "kitti" ? eval::TrajectoryFormat::kKitti : eval::TrajectoryFormat::kTum;
  }
  return f == eval::TrajectoryFormat::kKitti ? eval::ReadKittiTrajectory(path) : eval::ReadTumTrajectory(path);
}

int Ate(const AteArgs& args) {
  absl::StatusOr<eval::Trajectory> gt = ReadTrajectory(args.gt, args.format);
  absl::StatusOr<eval::Trajectory> est = gt.ok() ? ReadTrajectory(args.est, args.format) : gt;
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
}  // namespace ratslam

int main(int argc, char** argv) {
  CLI::App app{"ratslam-eval: run the RatSLAM engine offline and evaluate what it builds"};
  app.require_subcommand(1);
  ratslam::RunArgs run;
  CLI::App* run_cmd = app.add_subcommand(
      "run", "run the engine over a dataset (default: the built-in simulated loop) and report the map");
  run_cmd->add_option("--config", run.config, "options file (protobuf text format or OpenRatSLAM INI)")
      ->check(CLI::ExistingFile);
  run_cmd->add_option("--dataset", run.dataset, "dataset folder or video file (default: the built-in simulated loop)")
      ->check(CLI::ExistingPath);
  run_cmd->add_option("--dataset-format", run.dataset_format, "auto, kitti, tum, folder, video or nordland")
      ->check(CLI::IsMember({"auto", "kitti", "tum", "folder", "video", "nordland"}));
  run_cmd->add_option("--camera", run.camera, "KITTI camera folder (image_0 grey, image_2 colour)");
  run_cmd->add_option("--odometry", run.odometry, "auto, dataset, groundtruth (differenced, with noise) or visual")
      ->check(CLI::IsMember({"auto", "dataset", "groundtruth", "visual"}));
  run_cmd->add_option("--odometry-seed", run.noise.seed, "seed of the odometry noise");
  run_cmd->add_option("--trans-sigma", run.noise.trans_sigma, "noise on translation speed, m/s");
  run_cmd->add_option("--rot-sigma", run.noise.rot_sigma, "noise on rotation speed, rad/s");
  run_cmd->add_option("--trans-scale", run.noise.trans_scale, "scale error of translation");
  run_cmd->add_option("--rot-bias", run.noise.rot_bias, "bias of rotation speed, rad/s");
  run_cmd->add_option("--first", run.first, "first frame");
  run_cmd->add_option("--step", run.step, "use every Nth frame")->check(CLI::PositiveNumber);
  run_cmd->add_option("--count", run.count, "at most this many frames (0: all)");
  run_cmd->add_option("--rate", run.rate_hz, "frame rate of folders without timestamps, Hz")->check(CLI::NonNegativeNumber);
  run_cmd->add_option("--align", run.align, "ATE alignment: se3, sim3 (monocular) or none")
      ->check(CLI::IsMember({"se3", "sim3", "none"}));
  run_cmd->add_option("--out", run.out, "write trajectory.tum, trajectory.kitti, frames.csv, summary.json here");
  run_cmd->add_option("--every", run.every, "print every Nth pose (0: a progress bar instead)")
      ->check(CLI::NonNegativeNumber);
  run_cmd->add_flag("--quiet", run.quiet, "no progress output");
  run_cmd->add_option("--laps", run.laps, "simulated loop: laps")->check(CLI::Range(1, 1000));
  run_cmd->add_option("--seed", run.seed, "simulated loop: world and noise seed");
  run.noise_given = [run_cmd](const char* flag) { return run_cmd->count(flag) > 0; };

  ratslam::AteArgs ate;
  CLI::App* ate_cmd = app.add_subcommand("ate", "absolute trajectory error of an estimate against ground truth");
  ate_cmd->add_option("--gt", ate.gt, "ground-truth trajectory (TUM or KITTI format)")->required()->check(CLI::ExistingFile);
  ate_cmd->add_option("--est", ate.est, "estimated trajectory (same format)")->required()->check(CLI::ExistingFile);
  ate_cmd->add_option("--format", ate.format, "kitti or tum (default: from the number of columns)")
      ->check(CLI::IsMember({"kitti", "tum"}));
  ate_cmd->add_option("--align", ate.align, "se3, sim3 (monocular scale) or none")
      ->check(CLI::IsMember({"se3", "sim3", "none"}));
  ate_cmd->add_option("--max-dt", ate.max_dt, "largest timestamp difference of a TUM pair, s (evo uses 0.01)")
      ->check(CLI::PositiveNumber);
  ate_cmd->add_option("--offset", ate.offset, "seconds added to the estimate's timestamps");
  ate_cmd->add_flag("--json", ate.json, "print one JSON object instead of the table");
  CLI11_PARSE(app, argc, argv);
  if (run_cmd->parsed()) return ratslam::Run(run);
  if (ate_cmd->parsed()) return ratslam::Ate(ate);
  return 2;
}
