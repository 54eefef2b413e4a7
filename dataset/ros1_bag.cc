// The one file that includes ROS 1 headers; compiled as C++17 (dataset/bag_reader.h says why).
#include "dataset/bag_reader.h"

#include <filesystem>
#include <map>
#include <optional>
#include <utility>

#include <nav_msgs/Odometry.h>
#include <rosbag/bag.h>
#include <rosbag/exceptions.h>
#include <rosbag/view.h>
#include <sensor_msgs/CompressedImage.h>
#include <sensor_msgs/Image.h>

#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "dataset/bag_image.h"
#include "dataset/ros1_bag_layout.h"

namespace ratslam::dataset::bag {
namespace {

MessageKind KindOf(const std::string& datatype) {
  if (datatype == "sensor_msgs/Image") return MessageKind::kImage;
  if (datatype == "sensor_msgs/CompressedImage") return MessageKind::kCompressedImage;
  if (datatype == "nav_msgs/Odometry") return MessageKind::kOdometry;
  return MessageKind::kOther;
}

std::string ExpectedMd5(MessageKind kind) {
  switch (kind) {
    case MessageKind::kImage:
      return ros::message_traits::MD5Sum<sensor_msgs::Image>::value();
    case MessageKind::kCompressedImage:
      return ros::message_traits::MD5Sum<sensor_msgs::CompressedImage>::value();
    case MessageKind::kOdometry:
      return ros::message_traits::MD5Sum<nav_msgs::Odometry>::value();
    case MessageKind::kOther:
      break;
  }
  return "";
}

// What librosbag throws, as a status that names the bag. Its messages say what it was
// doing ("Error reading from file: wanted 389 bytes, read 296 bytes"), not what to do.
absl::Status FromBagException(const std::string& path, const std::exception& e) {
  const std::string what = e.what();
  if (dynamic_cast<const rosbag::BagUnindexedException*>(&e) != nullptr) {
    return absl::FailedPreconditionError(absl::StrCat(
        path, " is not indexed (a recording that was not closed); run `rosbag reindex ", path, "` and try again"));
  }
  if (absl::StartsWith(what, "Unknown compression: ")) {
    return absl::UnimplementedError(
        absl::StrCat(path, ": chunk compression \"", what.substr(21), "\" is not supported (none, bz2 and lz4 are)"));
  }
  return absl::DataLossError(
      absl::StrCat(path, ": not a readable ROS 1 bag (truncated, damaged or not a bag): ", what));
}

double Seconds(const ros::Time& t) { return static_cast<double>(t.sec) + 1e-9 * static_cast<double>(t.nsec); }

// Whether the uint8[] of a serialised sensor_msgs/Image or CompressedImage fits in its
// bytes (strings roscpp checks itself). ROS 1's wire format is little endian.
bool ArraysFit(const std::vector<uint8_t>& bytes, MessageKind kind) {
  size_t at = 0;
  const auto skip = [&](size_t n) {
    if (bytes.size() - at < n) return false;
    at += n;
    return true;
  };
  const auto length = [&](uint32_t* n) {
    if (bytes.size() - at < 4) return false;
    *n = static_cast<uint32_t>(bytes[at]) | static_cast<uint32_t>(bytes[at + 1]) << 8 |
         static_cast<uint32_t>(bytes[at + 2]) << 16 | static_cast<uint32_t>(bytes[at + 3]) << 24;
    at += 4;
    return true;
  };
  const auto string = [&] {
    uint32_t n = 0;
    return length(&n) && skip(n);
  };
  uint32_t data = 0;
  if (!skip(12) || !string()) return false;  // header: seq, stamp, frame_id
  if (kind == MessageKind::kCompressedImage) {
    if (!string()) return false;                   // format
  } else if (!skip(8) || !string() || !skip(5)) {  // height, width, encoding, is_bigendian, step
    return false;
  }
  return length(&data) && data <= bytes.size() - at;
}

class Ros1Reader final : public BagReader {
 public:
  absl::Status OpenBag(const std::string& path) {
    path_ = path;
    try {
      bag_.open(path, rosbag::bagmode::Read);
      rosbag::View all(bag_);
      std::map<std::string, size_t> index;  // topic -> topics_ entry
      for (const rosbag::ConnectionInfo* c : all.getConnections()) {
        auto [it, added] = index.emplace(c->topic, topics_.size());
        if (added) {
          BagTopic t;
          t.topic = c->topic;
          t.datatype = c->datatype;
          t.md5sum = c->md5sum;
          t.kind = KindOf(c->datatype);
          t.expected_md5sum = ExpectedMd5(t.kind);
          t.readable = t.kind != MessageKind::kOther && t.md5sum == t.expected_md5sum;
          t.messages = rosbag::View(bag_, rosbag::TopicQuery(c->topic)).size();
          topics_.push_back(std::move(t));
        } else if (topics_[it->second].datatype != c->datatype) {
          // Two publishers of different types on one topic: readable as neither.
          BagTopic& t = topics_[it->second];
          t.datatype = absl::StrCat(t.datatype, " and ", c->datatype);
          t.kind = MessageKind::kOther;
          t.readable = false;
        } else if (topics_[it->second].md5sum != c->md5sum &&
                   !absl::StrContains(topics_[it->second].md5sum, c->md5sum)) {
          // Two versions of the type on one topic: refused rather than half read.
          BagTopic& t = topics_[it->second];
          t.md5sum = absl::StrCat(t.md5sum, " and ", c->md5sum);
          t.readable = false;
        }
      }
    } catch (const std::exception& e) {
      return FromBagException(path, e);
    }
    return absl::OkStatus();
  }

  absl::Status Scan(const std::string& image_topic, const std::string& odom_topic,
                    const std::function<void(const ImageStamp&)>& on_image,
                    const std::function<void(const TwistSample&)>& on_twist) override {
    images_.clear();
    image_topic_ = image_topic;
    image_kind_ = KindOfTopic(image_topic);
    std::vector<std::string> wanted = {image_topic};
    if (!odom_topic.empty()) wanted.push_back(odom_topic);
    std::string at;  // the message being read, for errors
    uint64_t odometry_messages = 0;
    try {
      rosbag::View view(bag_, rosbag::TopicQuery(wanted));
      for (const rosbag::MessageInstance& m : view) {
        const double record_time = Seconds(m.getTime());
        if (m.getTopic() == image_topic) {
          at = absl::StrCat(image_topic, " #", images_.size());
          ImageStamp s;
          s.record_time = record_time;
          if (image_kind_ == MessageKind::kImage) {
            absl::StatusOr<sensor_msgs::Image> image = Decode<sensor_msgs::Image>(m, image_kind_, at);
            if (!image.ok()) return image.status();
            if (absl::Status st = CheckRaw(*image, images_.size()); !st.ok()) return st;
            s.stamp = Seconds(image->header.stamp);
          } else {
            absl::StatusOr<sensor_msgs::CompressedImage> compressed =
                Decode<sensor_msgs::CompressedImage>(m, image_kind_, at);
            if (!compressed.ok()) return compressed.status();
            if (!IsJpegOrPng(compressed->format)) {
              return absl::InvalidArgumentError(absl::StrCat(path_, ": ", at, " is in format \"", compressed->format,
                                                             "\"; JPEG and PNG are supported"));
            }
            s.stamp = Seconds(compressed->header.stamp);
          }
          images_.push_back(m);
          on_image(s);
        } else {
          at = absl::StrCat(odom_topic, " #", odometry_messages++);
          absl::StatusOr<nav_msgs::Odometry> odometry = Decode<nav_msgs::Odometry>(m, MessageKind::kOdometry, at);
          if (!odometry.ok()) return odometry.status();
          on_twist(TwistSample{Seconds(odometry->header.stamp), record_time, odometry->twist.twist.linear.x,
                               odometry->twist.twist.angular.z});
        }
      }
    } catch (const std::exception& e) {
      return FromBagException(path_, e);
    }
    return absl::OkStatus();
  }

  absl::StatusOr<cv::Mat> DecodeImage(size_t k, std::string* name) override {
    *name = absl::StrCat(image_topic_, " #", k);
    if (k >= images_.size()) {
      return absl::OutOfRangeError(absl::StrCat(path_, ": no image ", k, " on ", image_topic_));
    }
    try {
      if (image_kind_ == MessageKind::kImage) {
        absl::StatusOr<sensor_msgs::Image> image = Decode<sensor_msgs::Image>(images_[k], image_kind_, *name);
        if (!image.ok()) return image.status();
        if (absl::Status s = CheckRaw(*image, k); !s.ok()) return s;
        return RawImageToMat(image->width, image->height, image->step, image->encoding, image->data.data());
      }
      absl::StatusOr<sensor_msgs::CompressedImage> compressed =
          Decode<sensor_msgs::CompressedImage>(images_[k], image_kind_, *name);
      if (!compressed.ok()) return compressed.status();
      return DecodeCompressedImage(compressed->data, compressed->format, absl::StrCat(path_, ": ", *name));
    } catch (const cv::Exception& e) {
      return absl::DataLossError(absl::StrCat(path_, ": ", *name, " does not decode: ", e.err));
    } catch (const std::bad_alloc&) {
      return absl::ResourceExhaustedError(absl::StrCat(path_, ": ", *name, " is too large to decode"));
    } catch (const std::exception& e) {
      return FromBagException(path_, e);
    }
  }

 private:
  absl::Status CheckRaw(const sensor_msgs::Image& image, size_t k) const {
    return CheckRawImage(image.width, image.height, image.step, image.encoding, image.data.size(),
                         absl::StrCat(path_, ": ", image_topic_, " #", k));
  }

  MessageKind KindOfTopic(const std::string& topic) const {
    for (const BagTopic& t : topics_) {
      if (t.topic == topic) return t.kind;
    }
    return MessageKind::kOther;
  }

  // `m` as a `Message`. roscpp sizes a uint8[] to the length its bytes claim before it
  // checks that they hold that many (ros/serialization.h), so a bag whose image claims
  // 4 GiB would get them: the images' lengths are checked against the message first.
  template <typename Message>
  absl::StatusOr<Message> Decode(const rosbag::MessageInstance& m, MessageKind kind, const std::string& at) {
    buffer_.resize(m.size());
    ros::serialization::OStream out(buffer_.data(), static_cast<uint32_t>(buffer_.size()));
    m.write(out);
    if (kind != MessageKind::kOdometry && !ArraysFit(buffer_, kind)) {
      return absl::DataLossError(
          absl::StrCat(path_, ": ", at, " (", buffer_.size(), " bytes) declares more data than it holds"));
    }
    Message message;
    try {
      ros::serialization::IStream in(buffer_.data(), static_cast<uint32_t>(buffer_.size()));
      ros::serialization::deserialize(in, message);
    } catch (const ros::Exception& e) {
      return absl::DataLossError(
          absl::StrCat(path_, ": ", at, " does not decode as ", m.getDataType(), ": ", e.what()));
    }
    return message;
  }

  rosbag::Bag bag_;
  std::string image_topic_;
  MessageKind image_kind_ = MessageKind::kOther;
  std::vector<rosbag::MessageInstance> images_;  // valid while bag_ is open
  std::vector<uint8_t> buffer_;                  // one message's bytes, reused
};

ros::Time RosTime(double seconds) {
  ros::Time t;
  t.fromSec(seconds);
  return t;
}

class Ros1Writer final : public BagWriter {
 public:
  absl::Status Open(const std::string& path, rosbag::CompressionType compression) {
    path_ = path;
    try {
      bag_.open(path, rosbag::bagmode::Write);
      bag_.setCompression(compression);
    } catch (const std::exception& e) {
      return absl::InternalError(absl::StrCat("cannot write ", path, ": ", e.what()));
    }
    return absl::OkStatus();
  }

  absl::Status WriteCompressedImage(const std::string& topic, double stamp, const std::string& format,
                                    const std::vector<uint8_t>& data) override {
    sensor_msgs::CompressedImage m;
    m.header.seq = seq_++;
    m.header.stamp = RosTime(stamp);
    m.header.frame_id = "camera";
    m.format = format;
    m.data = data;
    return Write(topic, m.header.stamp, m);
  }

  absl::Status WriteOdometry(const std::string& topic, double stamp, double v_trans, double v_rot) override {
    nav_msgs::Odometry m;
    m.header.seq = seq_++;
    m.header.stamp = RosTime(stamp);
    m.header.frame_id = "odom";
    m.child_frame_id = "base_link";
    m.pose.pose.orientation.w = 1;
    m.twist.twist.linear.x = v_trans;
    m.twist.twist.angular.z = v_rot;
    return Write(topic, m.header.stamp, m);
  }

  absl::Status Close() override {
    try {
      bag_.close();
    } catch (const std::exception& e) {
      return absl::DataLossError(absl::StrCat("closing ", path_, ": ", e.what()));
    }
    return absl::OkStatus();
  }

 private:
  template <typename Message>
  absl::Status Write(const std::string& topic, const ros::Time& time, const Message& m) {
    try {
      bag_.write(topic, time, m);
    } catch (const std::exception& e) {
      return absl::DataLossError(absl::StrCat("writing ", path_, ": ", e.what()));
    }
    return absl::OkStatus();
  }

  std::string path_;
  rosbag::Bag bag_;
  uint32_t seq_ = 0;
};

}  // namespace

absl::StatusOr<std::unique_ptr<BagWriter>> CreateRos1Bag(const std::string& path, const std::string& compression) {
  rosbag::CompressionType type = rosbag::compression::Uncompressed;
  if (compression == "bz2") {
    type = rosbag::compression::BZ2;
  } else if (compression == "lz4") {
    type = rosbag::compression::LZ4;
  } else if (compression != "none") {
    return absl::InvalidArgumentError(
        absl::StrCat("bag compression \"", compression, "\" is none of none, bz2 and lz4"));
  }
  auto writer = std::make_unique<Ros1Writer>();
  if (absl::Status s = writer->Open(path, type); !s.ok()) return s;
  return std::unique_ptr<BagWriter>(std::move(writer));
}

absl::StatusOr<std::unique_ptr<BagReader>> OpenRos1Bag(const std::string& path) {
  std::error_code error;
  if (!std::filesystem::is_regular_file(path, error)) {
    return absl::NotFoundError(absl::StrCat("no ROS 1 bag at ", path));
  }
  if (absl::Status s = CheckRos1BagLayout(path); !s.ok()) return s;
  auto reader = std::make_unique<Ros1Reader>();
  if (absl::Status s = reader->OpenBag(path); !s.ok()) return s;
  return std::unique_ptr<BagReader>(std::move(reader));
}

}  // namespace ratslam::dataset::bag
