// ROS bags' images and odometry: ROS 1 bags through Debian's librosbag_storage
// (ros1_bag.cc), ROS 2 bags (rosbag2's SQLite storage) through SQLite and libfastcdr
// (ros2_bag.cc), behind one reader that dataset/rosbag_dataset.h makes a dataset of.
//
// This header names no ROS type: ROS 1's generated message headers do not compile as
// C++20 (they use std::allocator<void>::rebind, which C++20 removed), so they live in one
// C++17 file behind this interface. Built without a kind's packages, its Open fails with
// Unimplemented and says which to install.
#ifndef RATSLAM_DATASET_BAG_READER_H_
#define RATSLAM_DATASET_BAG_READER_H_

#include <cstdint>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "absl/status/status.h"
#include "absl/status/statusor.h"
#include "opencv2/core.hpp"

namespace ratslam::dataset::bag {

// The message types the reader decodes.
enum class MessageKind { kOther, kImage, kCompressedImage, kOdometry };

struct BagTopic {
  std::string topic;
  std::string datatype;                    // as the bag names it: "sensor_msgs/Image", "sensor_msgs/msg/Image"
  MessageKind kind = MessageKind::kOther;  // from the datatype
  // ROS 1 bags: the md5sum of the message definition recorded, and the one this build
  // reads. A known datatype with another md5sum was recorded with another version of the
  // message. Empty for ROS 2 bags, which record none.
  std::string md5sum;
  std::string expected_md5sum;
  // For ROS 2: the serialization is CDR.
  bool readable = false;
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
  virtual ~BagReader() = default;

  const std::string& path() const { return path_; }
  const std::vector<BagTopic>& topics() const { return topics_; }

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

// Opens and indexes a ROS 1 bag file. NotFound for a missing file, DataLoss for a truncated
// or non-bag file, FailedPrecondition for an unindexed one (a recording never closed);
// each message names the file and what to do.
absl::StatusOr<std::unique_ptr<BagReader>> OpenRos1Bag(const std::string& path);

// Opens a ROS 2 bag: a rosbag2 folder (metadata.yaml and its .db3 files) or one .db3 file.
// Unimplemented for a storage other than SQLite (MCAP) or compressed files; DataLoss for
// a file that is not such a database.
absl::StatusOr<std::unique_ptr<BagReader>> OpenRos2Bag(const std::string& path);

// Writes a bag of compressed images and odometry, for benchmarks, tests and tools that
// make data (recording a robot is `rosbag record`'s job). Not thread-safe.
class BagWriter {
 public:
  virtual ~BagWriter() = default;

  // Recorded at `stamp` (seconds), which is also the header stamp.
  virtual absl::Status WriteCompressedImage(const std::string& topic, double stamp, const std::string& format,
                                            const std::vector<uint8_t>& data) = 0;
  virtual absl::Status WriteOdometry(const std::string& topic, double stamp, double v_trans, double v_rot) = 0;
  // Writes the index; a bag not closed is unreadable until `rosbag reindex`.
  virtual absl::Status Close() = 0;
};

// A ROS 1 bag file; `compression`: "none", "bz2" or "lz4". Unimplemented without ROS 1.
absl::StatusOr<std::unique_ptr<BagWriter>> CreateRos1Bag(const std::string& path, const std::string& compression);
// A rosbag2 folder (metadata.yaml and one .db3 file, CDR messages).
absl::StatusOr<std::unique_ptr<BagWriter>> CreateRos2Bag(const std::string& folder);

}  // namespace ratslam::dataset::bag

#endif  // RATSLAM_DATASET_BAG_READER_H_
