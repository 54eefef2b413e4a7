// The ROS 2 side of dataset/bag_reader.h in a build without libfastcdr and yaml-cpp: it says
// which to install.
#include "dataset/bag_reader.h"

namespace ratslam::dataset::bag {
namespace {

absl::Status Missing(const std::string& path) {
  return absl::UnimplementedError(path +
                                  ": this build reads and writes no ROS 2 bags; install libfastcdr-dev and "
                                  "libyaml-cpp-dev (scripts/debian-packages-ros.txt) and build again");
}

}  // namespace

absl::StatusOr<std::unique_ptr<BagReader>> OpenRos2Bag(const std::string& path) { return Missing(path); }

absl::StatusOr<std::unique_ptr<BagWriter>> CreateRos2Bag(const std::string& folder) { return Missing(folder); }

}  // namespace ratslam::dataset::bag
