// The command-line options that say where frames come from (--dataset and its options, or
// the built-in simulated loop), shared by ratslam-eval and ratslam-client.
#ifndef RATSLAM_CLI_DATASET_ARGS_H_
#define RATSLAM_CLI_DATASET_ARGS_H_

#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "CLI/CLI.hpp"
#include "absl/status/statusor.h"
#include "dataset/dataset.h"
#include "dataset/odometry.h"

namespace ratslam::cli {

// Where the frames come from, shared by every subcommand that runs over a dataset.
struct DatasetArgs {
  std::string path;  // empty: the built-in simulated loop
  std::string format = "auto";
  std::string camera = "image_0";
  std::string odometry = "auto";
  dataset::OdometryNoise noise;
  // --odometry-seeds as given ("1,2,5" or "1-5"); empty: noise.seed once.
  std::string seeds;
  size_t first = 0, step = 1, count = 0;
  double rate_hz = 0;
  // ROS bags: topics (empty: OpenRatSLAM's names under the topic root, which is
  // --topic-root, else the [general] topic_root of an OpenRatSLAM INI in config_path).
  std::string image_topic, odom_topic, topic_root;
  std::string config_path;  // the tool's --config, set by the tool
  int laps = 2;             // the simulated loop
  uint64_t seed = 7;
  // Which noise options were given: the simulated loop has its own noise defaults.
  std::function<bool(const char*)> given = [](const char*) { return false; };
};

// Adds --dataset, --dataset-format, --camera, --odometry and its noise, --first, --step,
// --count, --rate, a bag's --image-topic, --odom-topic and --topic-root, and the simulated
// loop's --laps and --seed to `app`.
void AddDatasetOptions(CLI::App* app, DatasetArgs& args);

// The dataset the options name; the simulated loop (sim/sim.h) without --dataset.
absl::StatusOr<std::unique_ptr<dataset::Dataset>> OpenDatasetFromArgs(const DatasetArgs& args);

// Adds --odometry-seeds to `app` (run and sweep repeat over them).
void AddSeedOptions(CLI::App* app, DatasetArgs& args);

// The seeds of --odometry-seeds: "1,2,5", "1-5" or a mix ("1-3,7"), at most 1000.
absl::StatusOr<std::vector<uint64_t>> ParseSeeds(const std::string& text);

// Why --odometry-seeds would give the same run for every seed: a dataset whose odometry
// is the ground truth differenced with no random noise to draw (--trans-sigma and
// --rot-sigma both 0; a bias or a scale is the same for every seed). Nullopt when the
// seeds differ, or none are given.
std::optional<std::string> SeedsWithoutNoise(const DatasetArgs& args);

// The odometry each of `seeds` gives (the dataset reopened with each; no image is
// decoded). InvalidArgument unless the odometry is derived with seeded noise: the ground
// truth differenced (--odometry groundtruth), or the built-in simulated loop.
absl::StatusOr<std::vector<std::vector<Odometry>>> OdometryForSeeds(const DatasetArgs& args,
                                                                    const std::vector<uint64_t>& seeds);

}  // namespace ratslam::cli

#endif  // RATSLAM_CLI_DATASET_ARGS_H_
