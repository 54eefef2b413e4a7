#include "cli/dataset_args.h"

#include "absl/strings/numbers.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_split.h"
#include "core/options.h"
#include "sim/sim.h"

namespace ratslam::cli {

using dataset::Dataset;
using dataset::DatasetFormat;
using dataset::DatasetOptions;
using dataset::OdometrySource;
using dataset::OpenDataset;
using dataset::ParseDatasetFormat;
using dataset::ParseOdometrySource;
using dataset::Subset;

void AddDatasetOptions(CLI::App* app, DatasetArgs& d) {
  app->add_option("--dataset", d.path,
                  "dataset folder (KITTI, TUM RGB-D, Nordland, images), video file, ROS 1 bag or rosbag2 folder or "
                  ".db3 (default: the built-in simulated loop)")
      ->check(CLI::ExistingPath);
  app->add_option("--dataset-format", d.format, "auto, kitti, tum, folder, video, nordland or rosbag")
      ->check(CLI::IsMember({"auto", "kitti", "tum", "folder", "video", "nordland", "rosbag"}));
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
  app->add_option("--image-topic", d.image_topic,
                  "bag: the sensor_msgs/Image or CompressedImage topic (default: <root>/camera/image[/compressed])");
  app->add_option("--odom-topic", d.odom_topic, "bag: the nav_msgs/Odometry topic (default: <root>/odom)");
  app->add_option("--topic-root", d.topic_root,
                  "bag: OpenRatSLAM's topic_root (default: the OpenRatSLAM INI's [general] topic_root, else none)");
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
    std::unique_ptr<Dataset> loop = sim::MakeLoopDataset(sequence);
    if (args.first == 0 && args.step == 1 && args.count == 0) return loop;
    return Subset(std::move(loop), args.first, args.step, args.count);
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
  d.image_topic = args.image_topic;
  d.odom_topic = args.odom_topic;
  d.topic_root = args.topic_root;
  if (!args.given("--topic-root") && !args.config_path.empty()) {
    absl::StatusOr<std::optional<std::string>> root = ReadOpenRatSlamTopicRoot(args.config_path);
    if (!root.ok()) return root.status();
    if (*root) d.topic_root = **root;
  }
  return OpenDataset(args.path, d);
}

void AddSeedOptions(CLI::App* app, DatasetArgs& d) {
  app->add_option("--odometry-seeds", d.seeds,
                  "repeat over these seeds of the odometry noise (1,2,5 or 1-5) and report mean and std "
                  "(instead of --odometry-seed)")
      ->excludes(app->get_option("--odometry-seed"));
}

absl::StatusOr<std::vector<uint64_t>> ParseSeeds(const std::string& text) {
  std::vector<uint64_t> seeds;
  for (absl::string_view part : absl::StrSplit(text, ',', absl::SkipWhitespace())) {
    const std::vector<absl::string_view> ends = absl::StrSplit(part, absl::MaxSplits('-', 1));
    uint64_t a = 0, b = 0;
    if (!absl::SimpleAtoi(ends[0], &a) || !absl::SimpleAtoi(ends.size() == 2 ? ends[1] : ends[0], &b) || b < a) {
      return absl::InvalidArgumentError(
          absl::StrCat("--odometry-seeds: \"", part, "\" is not a seed or a range A-B with A <= B"));
    }
    for (uint64_t s = a; s <= b; ++s) {
      if (seeds.size() == 1000) return absl::InvalidArgumentError("--odometry-seeds: at most 1000 seeds");
      seeds.push_back(s);
    }
  }
  if (seeds.empty()) return absl::InvalidArgumentError("--odometry-seeds names no seed");
  return seeds;
}

std::optional<std::string> SeedsWithoutNoise(const DatasetArgs& args) {
  // The built-in loop has noise of its own by default.
  if (args.seeds.empty() || args.path.empty() || args.odometry != "groundtruth") return std::nullopt;
  if (args.noise.trans_sigma != 0 || args.noise.rot_sigma != 0) return std::nullopt;
  return std::string(
      "--odometry-seeds with no noise to draw: --trans-sigma and --rot-sigma are 0, so every seed gives the same "
      "odometry and the spread is 0 (docs/reproducing.md uses --rot-bias 0.002 --trans-sigma 0.2 --rot-sigma 0.01)");
}

absl::StatusOr<std::vector<std::vector<Odometry>>> OdometryForSeeds(const DatasetArgs& args,
                                                                    const std::vector<uint64_t>& seeds) {
  if (!args.path.empty() && args.odometry != "groundtruth") {
    return absl::InvalidArgumentError(
        "--odometry-seeds repeats over the seeds of the odometry noise, which only --odometry groundtruth (or the "
        "built-in simulated loop) adds");
  }
  std::vector<std::vector<Odometry>> runs;
  for (uint64_t seed : seeds) {
    DatasetArgs one = args;
    one.noise.seed = seed;
    absl::StatusOr<std::unique_ptr<Dataset>> dataset = OpenDatasetFromArgs(one);
    if (!dataset.ok()) return dataset.status();
    runs.push_back((*dataset)->odometry());
  }
  return runs;
}

}  // namespace ratslam::cli
