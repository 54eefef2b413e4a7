// BagReader in a build without Debian's ROS 1 packages: it says which to install.
#include "eval/ros1_bag.h"

namespace ratslam::eval::ros1 {

std::string BagReader::ExpectedMd5(MessageKind) { return ""; }

absl::StatusOr<std::unique_ptr<BagReader>> BagReader::Open(const std::string& path) {
  return absl::UnimplementedError(
      path +
      ": this build reads no ROS 1 bags; install librosbag-storage-dev, libsensor-msgs-dev and "
      "libnav-msgs-dev (scripts/debian-packages-ros.txt) and build again");
}

absl::StatusOr<std::unique_ptr<BagWriter>> BagWriter::Create(const std::string& path, const std::string&) {
  return absl::UnimplementedError(path + ": this build writes no ROS 1 bags (scripts/debian-packages-ros.txt)");
}

}  // namespace ratslam::eval::ros1
