// The one file that includes ROS 1 headers; compiled as C++17 (eval/bag_reader.h says why).
#include "eval/bag_reader.h"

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

#include "absl/strings/ascii.h"
#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "opencv2/imgcodecs.hpp"
#include "opencv2/imgproc.hpp"

namespace ratslam::eval::bag {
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

int ChannelsOf(const std::string& encoding) {
  if (encoding == "mono8") return 1;
  if (encoding == "bgr8" || encoding == "rgb8") return 3;
  return 0;
}

bool IsJpegOrPng(const std::string& format) {
  // image_transport writes "bgr8; jpeg compressed bgr8", others "jpeg", "jpg" or "png".
  const std::string f = absl::AsciiStrToLower(format);
  return absl::StrContains(f, "jpeg") || absl::StrContains(f, "jpg") || absl::StrContains(f, "png");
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
    std::vector<std::string> wanted = {image_topic};
    if (!odom_topic.empty()) wanted.push_back(odom_topic);
    try {
      rosbag::View view(bag_, rosbag::TopicQuery(wanted));
      for (const rosbag::MessageInstance& m : view) {
        const double record_time = Seconds(m.getTime());
        if (m.getTopic() == image_topic) {
          ImageStamp s;
          s.record_time = record_time;
          if (auto image = m.instantiate<sensor_msgs::Image>()) {
            if (absl::Status st = CheckRaw(*image, images_.size()); !st.ok()) return st;
            s.stamp = Seconds(image->header.stamp);
          } else if (auto compressed = m.instantiate<sensor_msgs::CompressedImage>()) {
            if (!IsJpegOrPng(compressed->format)) {
              return absl::InvalidArgumentError(absl::StrCat(path_, ": ", image_topic, " #", images_.size(),
                                                             " is in format \"", compressed->format,
                                                             "\"; JPEG and PNG are supported"));
            }
            s.stamp = Seconds(compressed->header.stamp);
          } else {
            return absl::InvalidArgumentError(
                absl::StrCat(path_, ": ", image_topic, " carries ", m.getDataType(), ", not an image"));
          }
          images_.push_back(m);
          on_image(s);
        } else if (auto odometry = m.instantiate<nav_msgs::Odometry>()) {
          on_twist(TwistSample{Seconds(odometry->header.stamp), record_time, odometry->twist.twist.linear.x,
                               odometry->twist.twist.angular.z});
        } else {
          return absl::InvalidArgumentError(
              absl::StrCat(path_, ": ", odom_topic, " carries ", m.getDataType(), ", not nav_msgs/Odometry"));
        }
      }
    } catch (const ros::serialization::StreamOverrunException& e) {
      return absl::DataLossError(absl::StrCat(path_, ": a message is shorter than its type says: ", e.what()));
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
      if (auto image = images_[k].instantiate<sensor_msgs::Image>()) {
        if (absl::Status s = CheckRaw(*image, k); !s.ok()) return s;
        const int channels = ChannelsOf(image->encoding);
        const cv::Mat view(static_cast<int>(image->height), static_cast<int>(image->width),
                           channels == 1 ? CV_8UC1 : CV_8UC3, image->data.data(), image->step);
        cv::Mat out;
        if (image->encoding == "rgb8") {
          cv::cvtColor(view, out, cv::COLOR_RGB2BGR);
        } else {
          out = view.clone();  // the message's buffer goes when `image` does
        }
        return out;
      }
      if (auto compressed = images_[k].instantiate<sensor_msgs::CompressedImage>()) {
        cv::Mat out = cv::imdecode(compressed->data, cv::IMREAD_UNCHANGED);
        if (out.empty()) {
          return absl::DataLossError(absl::StrCat(path_, ": ", *name, " (", compressed->format, ", ",
                                                  compressed->data.size(), " bytes) does not decode"));
        }
        return out;
      }
    } catch (const ros::serialization::StreamOverrunException& e) {
      return absl::DataLossError(absl::StrCat(path_, ": ", *name, " is shorter than its type says: ", e.what()));
    } catch (const std::exception& e) {
      return FromBagException(path_, e);
    }
    return absl::InvalidArgumentError(absl::StrCat(path_, ": ", *name, " is not an image"));
  }

 private:
  absl::Status CheckRaw(const sensor_msgs::Image& image, size_t k) const {
    const int channels = ChannelsOf(image.encoding);
    if (channels == 0) {
      return absl::InvalidArgumentError(absl::StrCat(path_, ": ", image_topic_, " #", k, " has encoding \"",
                                                     image.encoding, "\"; mono8, bgr8 and rgb8 are supported"));
    }
    const uint64_t row = static_cast<uint64_t>(image.width) * static_cast<uint64_t>(channels);
    if (image.width == 0 || image.height == 0 || image.step < row ||
        image.data.size() < static_cast<uint64_t>(image.step) * image.height) {
      return absl::DataLossError(absl::StrCat(path_, ": ", image_topic_, " #", k, " is ", image.width, "x",
                                              image.height, " ", image.encoding, " with step ", image.step,
                                              " but carries ", image.data.size(), " bytes"));
    }
    return absl::OkStatus();
  }

  rosbag::Bag bag_;
  std::string image_topic_;
  std::vector<rosbag::MessageInstance> images_;  // valid while bag_ is open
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
  auto reader = std::make_unique<Ros1Reader>();
  if (absl::Status s = reader->OpenBag(path); !s.ok()) return s;
  return std::unique_ptr<BagReader>(std::move(reader));
}

}  // namespace ratslam::eval::bag
