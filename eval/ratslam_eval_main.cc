// ratslam-eval: runs the engine offline and evaluates what it built.
//
//   ratslam-eval run [--config FILE] [--laps N] [--seed S] [--poses FILE] [--every N]
//   ratslam-eval ate --gt FILE --est FILE [--format kitti|tum] [--align se3|sim3|none]
//                    [--max-dt S] [--offset S] [--json]
//
// `run` drives the engine around the built-in simulated loop route (eval/sim.h), printing
// poses as it goes and, at the end, the map's statistics and its error against the ground
// truth next to plain dead reckoning.
#include <chrono>
#include <cmath>
#include <cstdio>
#include <string>
#include <vector>

#include "CLI/CLI.hpp"
#include "core/angles.h"
#include "core/engine.h"
#include "core/options.h"
#include "eval/ate.h"
#include "eval/sim.h"

namespace ratslam {
namespace {

struct RunArgs {
  std::string config;
  int laps = 2;
  uint64_t seed = 7;
  double rate_hz = 5;
  double rot_bias = 0.01;
  std::string poses_path;
  int every = 50;
};

void PrintAte(const char* name, const std::vector<Pose2D>& truth, const std::vector<Pose2D>& estimate) {
  absl::StatusOr<eval::AteResult> e = eval::ComputePlanarAte(truth, estimate);
  if (!e.ok()) {
    std::printf("    %-28s %s\n", name, std::string(e.status().message()).c_str());
    return;
  }
  std::printf("    %-28s mean %6.2f  median %6.2f  max %6.2f  (%zu poses)\n", name, e->mean, e->median, e->max, e->n);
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
  std::unique_ptr<Map> map = (*engine)->NewMap();
  Agent agent = (*engine)->NewAgent();

  sim::LoopSequenceOptions sequence_options;
  sequence_options.seed = args.seed;
  sequence_options.laps = args.laps;
  sequence_options.rate_hz = args.rate_hz;
  sequence_options.noise.rot_bias = args.rot_bias;
  sequence_options.noise.trans_sigma = 0.05;
  sequence_options.noise.rot_sigma = 0.01;
  const sim::LoopSequence sequence(sequence_options);
  const sim::CameraOptions& camera = sequence.camera();

  std::FILE* poses = nullptr;
  if (!args.poses_path.empty()) {
    poses = std::fopen(args.poses_path.c_str(), "w");
    if (poses == nullptr) {
      std::fprintf(stderr, "ratslam-eval: cannot write %s\n", args.poses_path.c_str());
      return 2;
    }
    std::fprintf(poses, "# timestamp x y z qx qy qz qw (TUM format, experience-map frame)\n");
  }

  std::printf("ratslam-eval run: simulated %gx%g m loop, %d laps, %zu frames of %dx%d pixels, seed %llu\n",
              sequence_options.width_m, sequence_options.depth_m, args.laps, sequence.size(), camera.width,
              camera.height, static_cast<unsigned long long>(args.seed));
  std::printf("%7s %8s %9s %9s %7s  %-8s %6s %7s  %6s %-8s %s\n", "frame", "t", "x", "y", "theta", "landmark",
              "id", "d", "exp", "action", "loops");

  std::vector<uint8_t> image;
  std::vector<Pose2D> estimate, truth, dead_reckoning, experience_truth;
  Pose2D odometry_pose = sequence.truth(0).pose;
  size_t counts[3] = {0, 0, 0};
  size_t loop_closures = 0;
  double engine_seconds = 0;
  for (size_t i = 0; i < sequence.size(); ++i) {
    sequence.Render(i, image);
    Frame frame;
    frame.timestamp = sequence.truth(i).t;
    frame.image = ImageView{image.data(), camera.width, camera.height, camera.width, PixelFormat::kGray8};
    frame.odometry = sequence.odometry(i);
    FrameResult result;
    const auto start = std::chrono::steady_clock::now();
    if (absl::Status s = (*engine)->Step(*map, agent, frame, &result); !s.ok()) {
      std::fprintf(stderr, "ratslam-eval: frame %zu: %s\n", i, std::string(s.message()).c_str());
      return 1;
    }
    engine_seconds += std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
    ++counts[static_cast<int>(result.landmark.kind)];
    loop_closures += result.loop_closure;

    // Dead reckoning with the same odometry, for comparison.
    if (i > 0) {
      const double dt = sequence.truth(i).t - sequence.truth(i - 1).t;
      odometry_pose.theta = WrapToPi(odometry_pose.theta + frame.odometry->v_rot * dt);
      odometry_pose.x += frame.odometry->v_trans * dt * std::cos(odometry_pose.theta);
      odometry_pose.y += frame.odometry->v_trans * dt * std::sin(odometry_pose.theta);
    }
    estimate.push_back(result.pose);
    truth.push_back(sequence.truth(i).pose);
    dead_reckoning.push_back(odometry_pose);
    if (result.new_experience) experience_truth.push_back(sequence.truth(i).pose);

    if (poses != nullptr) {
      std::fprintf(poses, "%.6f %.6f %.6f 0 0 0 %.9f %.9f\n", frame.timestamp, result.pose.x, result.pose.y,
                   std::sin(result.pose.theta / 2), std::cos(result.pose.theta / 2));
    }
    if (args.every > 0 && i % static_cast<size_t>(args.every) == 0) {
      std::printf("%7zu %8.2f %9.3f %9.3f %7.3f  %-8s %6d %7.4f  %6d %-8s %zu\n", i, frame.timestamp,
                  result.pose.x, result.pose.y, result.pose.theta, LandmarkKindName(result.landmark.kind),
                  result.landmark.id == kNoId ? -1 : static_cast<int>(result.landmark.id),
                  std::isfinite(result.landmark.distance) ? result.landmark.distance : -1.0,
                  result.experience_id ? static_cast<int>(*result.experience_id) : -1,
                  ExperienceActionName(result.action), loop_closures);
    }
  }
  if (poses != nullptr) std::fclose(poses);

  std::vector<Pose2D> experiences;
  for (const Experience& e : map->graph().experiences()) experiences.push_back({e.x, e.y, e.th});

  std::printf("\nmap statistics\n");
  std::printf("  frames          %zu (%.0f frames/s in the engine)\n", sequence.size(),
              static_cast<double>(sequence.size()) / std::max(engine_seconds, 1e-9));
  std::printf("  landmarks       %u (frames: %zu created, %zu matched, %zu with no landmark)\n",
              map->templates().size(), counts[static_cast<int>(LandmarkKind::kCreated)],
              counts[static_cast<int>(LandmarkKind::kMatched)], counts[static_cast<int>(LandmarkKind::kNone)]);
  std::printf("  experiences     %u\n", map->graph().size());
  std::printf("  links           %zu (%zu frames closed a loop)\n", map->graph().links().size(), loop_closures);
  std::printf("  template bytes  %zu\n", map->template_bytes());
  std::printf("  graph bytes     %zu\n", map->graph_bytes());
  std::printf("  position error against ground truth after rigid alignment (m)\n");
  PrintAte("final map (experiences)", experience_truth, experiences);
  PrintAte("poses as reported online", truth, estimate);
  PrintAte("odometry alone", truth, dead_reckoning);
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
  CLI::App* run_cmd = app.add_subcommand("run", "drive the engine around the built-in simulated loop route");
  run_cmd->add_option("--config", run.config, "options file (protobuf text format or OpenRatSLAM INI)")
      ->check(CLI::ExistingFile);
  run_cmd->add_option("--laps", run.laps, "laps of the route")->check(CLI::Range(1, 1000));
  run_cmd->add_option("--seed", run.seed, "world and odometry-noise seed");
  run_cmd->add_option("--rate", run.rate_hz, "frames per second")->check(CLI::Range(0.5, 100.0));
  run_cmd->add_option("--rot-bias", run.rot_bias, "odometry rotation bias, rad/s");
  run_cmd->add_option("--poses", run.poses_path, "write every pose here (TUM format)");
  run_cmd->add_option("--every", run.every, "print every Nth pose (0: none)")->check(CLI::NonNegativeNumber);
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
