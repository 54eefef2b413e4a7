// The two bag readers on any bytes: as a ROS 1 bag (through the layout check, then
// librosbag) and as a rosbag2 .db3 (SQLite, defensive, schema checked). Whatever the bytes,
// an error or topics whose messages decode, and never a crash, a hang or an allocation a
// bag's own numbers ask for (run_target.sh caps the RSS at 2 GiB and each input at 10 s).
#include <unistd.h>

#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <string>

#include "dataset/bag_reader.h"

namespace {

std::string Temp(const char* suffix) { return "/tmp/ratslam_fuzz_bag_" + std::to_string(getpid()) + suffix; }

void Write(const std::string& path, const uint8_t* data, size_t size) {
  std::remove(path.c_str());
  FILE* f = std::fopen(path.c_str(), "wb");
  if (f == nullptr) return;
  std::fwrite(data, 1, size, f);
  std::fclose(f);
}

// Reads what a tool would: the first image topic and the first odometry topic, and a few
// of the images.
void Read(ratslam::dataset::bag::BagReader& reader) {
  using ratslam::dataset::bag::MessageKind;
  std::string image, odometry;
  for (const auto& topic : reader.topics()) {
    if (!topic.readable) continue;
    if (image.empty() && (topic.kind == MessageKind::kImage || topic.kind == MessageKind::kCompressedImage)) {
      image = topic.topic;
    }
    if (odometry.empty() && topic.kind == MessageKind::kOdometry) odometry = topic.topic;
  }
  if (image.empty()) return;
  size_t images = 0;
  if (!reader
           .Scan(
               image, odometry, [&](const auto&) { ++images; }, [](const auto&) {})
           .ok())
    return;
  for (size_t k = 0; k < images && k < 3; ++k) {
    std::string name;
    (void)reader.DecodeImage(k, &name);
  }
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  static const std::string ros1 = Temp(".bag"), ros2 = Temp(".db3");
  Write(ros1, data, size);
  if (auto reader = ratslam::dataset::bag::OpenRos1Bag(ros1); reader.ok()) Read(**reader);
  Write(ros2, data, size);
  if (auto reader = ratslam::dataset::bag::OpenRos2Bag(ros2); reader.ok()) Read(**reader);
  return 0;
}
