// The ROS 1 side of dataset/bag_reader.h in a build without Debian's ROS 1 packages: it says
// which to install.
#include "dataset/bag_reader.h"

namespace ratslam::dataset::bag {
namespace {

absl::Status Missing(const std::string& path) {
  return absl::UnimplementedError(
      path +
      ": this build reads and writes no ROS 1 bags; install librosbag-storage-dev, libsensor-msgs-dev and "
      "libnav-msgs-dev (scripts/debian-packages-ros.txt) and build again");
}

}  // namespace

absl::StatusOr<std::unique_ptr<BagReader>> OpenRos1Bag(const std::string& path) { return Missing(path); }

absl::StatusOr<std::unique_ptr<BagWriter>> CreateRos1Bag(const std::string& path, const std::string&) {
  return Missing(path);
}

}  // namespace ratslam::dataset::bag
