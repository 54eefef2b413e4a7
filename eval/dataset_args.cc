#include "eval/dataset_args.h"

#include "eval/sim.h"

namespace ratslam::eval {

void AddDatasetOptions(CLI::App* app, DatasetArgs& d) {
  app->add_option("--dataset", d.path, "dataset folder or video file (default: the built-in simulated loop)")
      ->check(CLI::ExistingPath);
  app->add_option("--dataset-format", d.format, "auto, kitti, tum, folder, video or nordland")
      ->check(CLI::IsMember({"auto", "kitti", "tum", "folder", "video", "nordland"}));
  app->add_option("--camera", d.camera, "KITTI camera folder (image_0 grey, image_2 colour)");
  app->add_option("--odometry", d.odometry, "auto, dataset, groundtruth (differenced, with noise) or visual")
      ->check(CLI::IsMember({"auto", "dataset", "groundtruth", "visual"}));
  app->add_option("--odometry-seed", d.noise.seed, "seed of the odometry noise");
  app->add_option("--trans-sigma", d.noise.trans_sigma, "noise on translation speed, m/s");
  app->add_option("--rot-sigma", d.noise.rot_sigma, "noise on rotation speed, rad/s");
  app->add_option("--trans-scale", d.noise.trans_scale, "scale error of translation");
  app->add_option("--rot-bias", d.noise.rot_bias, "bias of rotation speed, rad/s");
  app->add_option("--first", d.first, "first frame");
  app->add_option("--step", d.step, "use every Nth frame")->check(CLI::PositiveNumber);
  app->add_option("--count", d.count, "at most this many frames (0: all)");
  app->add_option("--rate", d.rate_hz, "frame rate of folders without timestamps, Hz")->check(CLI::NonNegativeNumber);
  app->add_option("--laps", d.laps, "simulated loop: laps")->check(CLI::Range(1, 1000));
  app->add_option("--seed", d.seed, "simulated loop: world and noise seed");
  d.given = [app](const char* flag) { return app->count(flag) > 0; };
}

absl::StatusOr<std::unique_ptr<Dataset>> OpenDatasetFromArgs(const DatasetArgs& args) {
  if (args.path.empty()) {
    sim::LoopSequenceOptions sequence;
    sequence.seed = args.seed;
    sequence.laps = args.laps;
    sequence.noise.rot_bias = args.given("--rot-bias") ? args.noise.rot_bias : 0.01;
    sequence.noise.trans_sigma = args.given("--trans-sigma") ? args.noise.trans_sigma : 0.05;
    sequence.noise.rot_sigma = args.given("--rot-sigma") ? args.noise.rot_sigma : 0.01;
    sequence.noise.trans_scale = args.noise.trans_scale;
    sequence.noise.seed = args.noise.seed;
    return sim::MakeLoopDataset(sequence);
  }
  DatasetOptions d;
  absl::StatusOr<DatasetFormat> format = ParseDatasetFormat(args.format);
  if (!format.ok()) return format.status();
  absl::StatusOr<OdometrySource> source = ParseOdometrySource(args.odometry);
  if (!source.ok()) return source.status();
  d.format = *format;
  d.odometry = *source;
  d.kitti_camera = args.camera;
  d.noise = args.noise;
  d.first = args.first;
  d.step = args.step;
  d.count = args.count;
  d.rate_hz = args.rate_hz;
  return OpenDataset(args.path, d);
}


}  // namespace ratslam::eval
