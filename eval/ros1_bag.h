// A ROS 1 bag's images and odometry, read through Debian's librosbag_storage.
//
// This header names no ROS type: ROS 1's generated message headers do not compile as
// C++20 (they use std::allocator<void>::rebind, which C++20 removed), so they live in one
// C++17 file, ros1_bag.cc, behind this interface. Built without the ROS packages, Open
// fails with Unimplemented and says which packages to install.
#ifndef RATSLAM_EVAL_ROS1_BAG_H_
#define RATSLAM_EVAL_ROS1_BAG_H_

#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "opencv2/core.hpp"

namespace ratslam::eval::ros1 {

// The message types the reader decodes.
enum class MessageKind { kOther, kImage, kCompressedImage, kOdometry };

inline const char* DatatypeName(MessageKind kind) {
  switch (kind) {
    case MessageKind::kImage:
      return "sensor_msgs/Image";
    case MessageKind::kCompressedImage:
      return "sensor_msgs/CompressedImage";
    case MessageKind::kOdometry:
      return "nav_msgs/Odometry";
    case MessageKind::kOther:
      break;
  }
  return "?";
}

struct BagTopic {
  std::string topic;
  std::string datatype;  // "sensor_msgs/Image", ...
  std::string md5sum;
  MessageKind kind = MessageKind::kOther;  // from the datatype
  // The md5sum is the one this build's message definition has: a topic of a known datatype
  // but another md5sum was recorded with another version of the message.
  bool md5_matches = false;
  uint64_t messages = 0;
};

// An image message's times, seconds: its header stamp and when the bag recorded it.
struct ImageStamp {
  double stamp = 0;
  double record_time = 0;
};

// A nav_msgs/Odometry message: header stamp, record time, and its twist's forward speed
// (linear.x, m/s) and turn rate (angular.z, rad/s), as OpenRatSLAM's nodes read it.
struct TwistSample {
  double stamp = 0;
  double record_time = 0;
  double v_trans = 0;
  double v_rot = 0;
};

// Thread safety: not thread-safe (the bag caches one decompressed chunk); one per thread.
class BagReader {
 public:
  // Opens and indexes the bag. NotFound for a missing file, DataLoss for a truncated or
  // non-bag file, FailedPrecondition for an unindexed one (a recording never closed); each
  // message names the file and what to do.
  static absl::StatusOr<std::unique_ptr<BagReader>> Open(const std::string& path);
  virtual ~BagReader() = default;

  const std::string& path() const { return path_; }
  const std::vector<BagTopic>& topics() const { return topics_; }
  // The md5sum of the datatype this build reads ("" for kOther).
  static std::string ExpectedMd5(MessageKind kind);

  // One pass over `image_topic` and `odom_topic` (empty: none) in the bag's record-time
  // order, the order `rosbag play` publishes them in. The image topic must be of kind
  // kImage or kCompressedImage, the odometry topic kOdometry (the caller checks topics()).
  // Image k of the pass is the one DecodeImage(k) decodes later. Unimplemented for a chunk
  // compression other than none, bz2 and lz4; DataLoss for a message that does not decode.
  virtual absl::Status Scan(const std::string& image_topic, const std::string& odom_topic,
                            const std::function<void(const ImageStamp&)>& on_image,
                            const std::function<void(const TwistSample&)>& on_twist) = 0;

  // Image k of the last Scan as 8-bit grey or BGR: sensor_msgs/Image in mono8, bgr8 or
  // rgb8, sensor_msgs/CompressedImage in JPEG or PNG. InvalidArgument for another encoding
  // or format, DataLoss for bytes that do not decode; `name` is "<topic> #k".
  virtual absl::StatusOr<cv::Mat> DecodeImage(size_t k, std::string* name) = 0;

 protected:
  std::string path_;
  std::vector<BagTopic> topics_;
};

// Writes a bag of compressed images and odometry, for benchmarks and tools that make test
// data (recording a robot is `rosbag record`'s job). Not thread-safe.
class BagWriter {
 public:
  // `compression`: "none", "bz2" or "lz4". Unimplemented in a build without ROS 1.
  static absl::StatusOr<std::unique_ptr<BagWriter>> Create(const std::string& path, const std::string& compression);
  virtual ~BagWriter() = default;

  // Recorded at `stamp` (seconds), which is also the header stamp.
  virtual absl::Status WriteCompressedImage(const std::string& topic, double stamp, const std::string& format,
                                            const std::vector<uint8_t>& data) = 0;
  virtual absl::Status WriteOdometry(const std::string& topic, double stamp, double v_trans, double v_rot) = 0;
  // Writes the index; a bag not closed is unreadable until `rosbag reindex`.
  virtual absl::Status Close() = 0;
};

}  // namespace ratslam::eval::ros1

#endif  // RATSLAM_EVAL_ROS1_BAG_H_
