#include "dataset/rosbag_dataset.h"

#include <algorithm>
#include <filesystem>

#include "absl/strings/ascii.h"
#include "absl/strings/match.h"
#include "absl/strings/str_cat.h"
#include "absl/strings/str_join.h"
#include "absl/strings/str_split.h"

namespace ratslam::dataset {
namespace {

using bag::BagTopic;
using bag::MessageKind;

bool IsImageKind(MessageKind kind) { return kind == MessageKind::kImage || kind == MessageKind::kCompressedImage; }

const BagTopic* FindTopic(const bag::BagReader& bag, const std::string& topic) {
  for (const BagTopic& t : bag.topics()) {
    if (t.topic == topic) return &t;
  }
  return nullptr;
}

// A topic the user named: as ROS resolves it (with its leading '/'), else as written (a
// recorder may have stored a name without one).
const BagTopic* FindNamedTopic(const bag::BagReader& bag, const std::string& topic) {
  const BagTopic* t = FindTopic(bag, TopicUnderRoot("", topic));
  return t != nullptr ? t : FindTopic(bag, topic);
}

// "/a (sensor_msgs/Image), /b (nav_msgs/Odometry)", for errors that say what the bag has.
std::string TopicList(const bag::BagReader& bag) {
  if (bag.topics().empty()) return "no topics at all";
  std::vector<std::string> parts;
  for (const BagTopic& t : bag.topics()) parts.push_back(absl::StrCat(t.topic, " (", t.datatype, ")"));
  return absl::StrJoin(parts, ", ");
}

// A topic given on the command line, as ROS names it (global, so with one leading '/').
std::string Global(const std::string& topic) { return TopicUnderRoot("", topic); }

// That `topic` exists and carries what this build reads, as `wanted` says.
absl::Status CheckTopic(const bag::BagReader& bag, const BagTopic& topic, bool image) {
  if (absl::StrContains(topic.datatype, " and ")) {
    return absl::InvalidArgumentError(absl::StrCat(bag.path(), ": ", topic.topic, " was recorded with two types (",
                                                   topic.datatype, "); a topic read must carry one"));
  }
  const bool right_kind = image ? IsImageKind(topic.kind) : topic.kind == MessageKind::kOdometry;
  if (!right_kind) {
    return absl::InvalidArgumentError(
        absl::StrCat(bag.path(), ": ", topic.topic, " is ", topic.datatype, ", expected ",
                     image ? "sensor_msgs/Image or sensor_msgs/CompressedImage" : "nav_msgs/Odometry"));
  }
  if (!topic.readable) {
    if (topic.md5sum.empty()) {
      return absl::InvalidArgumentError(
          absl::StrCat(bag.path(), ": ", topic.topic, " is not serialised as CDR, which is all this build reads"));
    }
    return absl::InvalidArgumentError(absl::StrCat(bag.path(), ": ", topic.topic, " is ", topic.datatype,
                                                   " with md5sum ", topic.md5sum, ", but this build reads md5sum ",
                                                   topic.expected_md5sum, " (another version of the message, or two)"));
  }
  if (topic.messages == 0) {
    return absl::InvalidArgumentError(absl::StrCat(bag.path(), ": ", topic.topic, " has no messages"));
  }
  return absl::OkStatus();
}

absl::StatusOr<const BagTopic*> ChooseImageTopic(const bag::BagReader& bag, const DatasetOptions& options,
                                                 std::string* notes) {
  if (!options.image_topic.empty()) {
    const BagTopic* t = FindNamedTopic(bag, options.image_topic);
    if (t == nullptr) {
      return absl::NotFoundError(absl::StrCat(bag.path(), " has no topic ", Global(options.image_topic),
                                              " (--image-topic); it has ", TopicList(bag)));
    }
    return t;
  }
  // OpenRatSLAM subscribes through image_transport to <root>/camera/image, whose
  // compressed transport records <root>/camera/image/compressed.
  const std::string raw = TopicUnderRoot(options.topic_root, "camera/image");
  const std::string compressed = raw + "/compressed";
  if (const BagTopic* t = FindTopic(bag, compressed)) return t;
  if (const BagTopic* t = FindTopic(bag, raw)) return t;
  std::vector<const BagTopic*> images;
  for (const BagTopic& t : bag.topics()) {
    if (IsImageKind(t.kind)) images.push_back(&t);
  }
  if (images.size() == 1) {
    absl::StrAppend(notes, "; ", images[0]->topic, " is the bag's only image topic (none is under the topic root \"",
                    options.topic_root, "\")");
    return images[0];
  }
  return absl::NotFoundError(absl::StrCat(bag.path(), " has no ", compressed, " or ", raw,
                                          " (OpenRatSLAM's topics under the topic root \"", options.topic_root,
                                          "\"); it has ", TopicList(bag),
                                          ". Name the image topic with --image-topic, or the root with --topic-root"));
}

}  // namespace

bool IsRos2Bag(const std::string& path) {
  return std::filesystem::is_directory(path) || absl::EndsWith(absl::AsciiStrToLower(path), ".db3");
}

std::string TopicUnderRoot(const std::string& root, const std::string& suffix) {
  std::vector<std::string> parts;
  for (const std::string& text : {root, suffix}) {
    for (absl::string_view p : absl::StrSplit(text, '/', absl::SkipEmpty())) parts.emplace_back(p);
  }
  return absl::StrCat("/", absl::StrJoin(parts, "/"));
}

absl::StatusOr<std::vector<Odometry>> PairOdometryWithImages(const std::vector<double>& image_stamps,
                                                             const std::vector<size_t>& odometry_before,
                                                             const std::vector<bag::TwistSample>& odometry,
                                                             const std::string& odom_topic) {
  std::vector<Odometry> frames(image_stamps.size());
  size_t counted = 0;  // messages that moved some frame
  size_t k = 1;        // the first message only starts the clock, as OpenRatSLAM's prev_time does
  for (size_t i = 0; i < image_stamps.size(); ++i) {
    double dx = 0, dtheta = 0;
    for (; k < odometry_before[i]; ++k) {
      const double dt = odometry[k].stamp - odometry[k - 1].stamp;
      if (dt < 0) {
        return absl::InvalidArgumentError(absl::StrCat("odometry message ", k, " on ", odom_topic, " is stamped ",
                                                       odometry[k].stamp, ", before message ", k - 1, " (",
                                                       odometry[k - 1].stamp, ")"));
      }
      dx += odometry[k].v_trans * dt;
      dtheta += odometry[k].v_rot * dt;
      if (i > 0 && dt > 0) ++counted;
    }
    const double frame_dt = i == 0 ? 0 : image_stamps[i] - image_stamps[i - 1];
    if (frame_dt > 0) frames[i] = Odometry{dx / frame_dt, dtheta / frame_dt};
  }
  if (counted == 0 && image_stamps.size() > 1 && !odometry.empty()) {
    // Silently standing still would be worse than no odometry at all.
    return absl::InvalidArgumentError(absl::StrCat(
        "none of the ", odometry.size(), " messages on ", odom_topic, " moves the robot between two images (they ",
        "are stamped ", odometry.front().stamp, " to ", odometry.back().stamp, ", the images ", image_stamps.front(),
        " to ", image_stamps.back(), ", in the bag's order); use --odometry visual, or another --odom-topic"));
  }
  return frames;
}

std::vector<Odometry> KeepOdometry(const std::vector<double>& stamps, const std::vector<Odometry>& odometry,
                                   const std::vector<size_t>& keep) {
  std::vector<Odometry> kept;
  kept.reserve(keep.size());
  for (size_t k = 0; k < keep.size(); ++k) {
    if (k == 0 || keep[k] == keep[k - 1] + 1) {
      kept.push_back(k == 0 ? Odometry{} : odometry[keep[k]]);  // as it was: no rounding
      continue;
    }
    double dx = 0, dtheta = 0;
    for (size_t i = keep[k - 1] + 1; i <= keep[k]; ++i) {
      const double dt = stamps[i] - stamps[i - 1];
      dx += odometry[i].v_trans * dt;
      dtheta += odometry[i].v_rot * dt;
    }
    const double dt = stamps[keep[k]] - stamps[keep[k - 1]];
    kept.push_back(Odometry{dx / dt, dtheta / dt});
  }
  return kept;
}

absl::StatusOr<BagFrames> ReadBagFrames(const std::string& path, const DatasetOptions& options) {
  absl::StatusOr<std::unique_ptr<bag::BagReader>> opened =
      IsRos2Bag(path) ? bag::OpenRos2Bag(path) : bag::OpenRos1Bag(path);
  if (!opened.ok()) return opened.status();
  BagFrames frames;
  frames.reader = std::move(*opened);
  const bag::BagReader& bag = *frames.reader;

  absl::StatusOr<const BagTopic*> image = ChooseImageTopic(bag, options, &frames.notes);
  if (!image.ok()) return image.status();
  if (absl::Status s = CheckTopic(bag, **image, /*image=*/true); !s.ok()) return s;
  frames.image_topic = (*image)->topic;

  // Odometry: the topic named, else OpenRatSLAM's <root>/odom when the bag has it. Its
  // St Lucia and New College runs make odometry from the images, so their bags may have none.
  if (options.odometry == OdometrySource::kAuto || options.odometry == OdometrySource::kDataset) {
    const std::string wanted =
        options.odom_topic.empty() ? TopicUnderRoot(options.topic_root, "odom") : Global(options.odom_topic);
    const BagTopic* odom =
        options.odom_topic.empty() ? FindTopic(bag, wanted) : FindNamedTopic(bag, options.odom_topic);
    if (odom == nullptr && options.odom_topic.empty()) {
      // A bag recorded under another root, or a config without one: its only odometry.
      std::vector<const BagTopic*> odometry;
      for (const BagTopic& t : bag.topics()) {
        if (t.kind == MessageKind::kOdometry) odometry.push_back(&t);
      }
      if (odometry.size() == 1) {
        odom = odometry[0];
        absl::StrAppend(&frames.notes, "; ", odom->topic, " is the bag's only odometry topic (", wanted,
                        " is not there)");
      }
    }
    const bool required = !options.odom_topic.empty() || options.odometry == OdometrySource::kDataset;
    if (odom == nullptr && required) {
      return absl::NotFoundError(absl::StrCat(path, " has no odometry topic ", wanted, "; it has ", TopicList(bag),
                                              ". Name it with --odom-topic, or use --odometry visual"));
    }
    if (odom != nullptr) {
      if (absl::Status s = CheckTopic(bag, *odom, /*image=*/false); !s.ok()) return s;
      frames.odom_topic = odom->topic;
    }
  }

  std::vector<bag::ImageStamp> images;
  std::vector<size_t> odometry_before;
  std::vector<bag::TwistSample> odometry;
  absl::Status scanned = frames.reader->Scan(
      frames.image_topic, frames.odom_topic,
      [&](const bag::ImageStamp& s) {
        images.push_back(s);
        odometry_before.push_back(odometry.size());
      },
      [&](const bag::TwistSample& s) { odometry.push_back(s); });
  if (!scanned.ok()) return scanned;
  if (images.empty()) return absl::InvalidArgumentError(absl::StrCat(path, ": no images on ", frames.image_topic));

  // Header stamps are the sensor's clock; a recorder that never set them leaves zeros,
  // and then the bag's record times are all there is.
  const auto unstamped = [](const auto& messages) {
    return std::all_of(messages.begin(), messages.end(), [](const auto& m) { return m.stamp == 0; });
  };
  const bool images_unstamped = unstamped(images);
  for (const bag::ImageStamp& s : images) frames.stamps.push_back(images_unstamped ? s.record_time : s.stamp);
  if (images_unstamped) absl::StrAppend(&frames.notes, "; image stamps are the bag's record times (headers are 0)");
  if (!frames.odom_topic.empty()) {
    if (odometry.size() < 2) {
      return absl::InvalidArgumentError(absl::StrCat(path, ": ", frames.odom_topic, " has ", odometry.size(),
                                                     " message(s) among the images; odometry needs at least two"));
    }
    if (unstamped(odometry)) {
      for (bag::TwistSample& s : odometry) s.stamp = s.record_time;
      absl::StrAppend(&frames.notes, "; odometry stamps are the bag's record times (headers are 0)");
    }
    absl::StatusOr<std::vector<Odometry>> paired =
        PairOdometryWithImages(frames.stamps, odometry_before, odometry, frames.odom_topic);
    if (!paired.ok()) return absl::InvalidArgumentError(absl::StrCat(path, ": ", paired.status().message()));
    frames.odometry = std::move(*paired);
  }
  return frames;
}

}  // namespace ratslam::dataset
