// The ROS-free half of ratslam-ros-bridge: one mapping or localisation session on a
// ratslam-server map, fed with images and odometry as a ROS robot publishes them, that
// reconnects and resumes when the server goes away.
//
// The ROS half (ratslam_ros_bridge_main.cc) is C++17, because ROS 1's message headers do
// not compile as C++20; this header names neither ROS nor gRPC types, so both halves can
// include it.
//
// Odometry is paired with images as OpenRatSLAM's nodes pair them (dataset/rosbag_dataset.h):
// each odometry message after the first counts its twist over the time since the one
// before, and an image closes the motion since the image before it. A frame that cannot be
// sent (the server is down, or the robot publishes faster than the server answers) is
// dropped, but its motion is not: it goes into the next frame sent.
#ifndef RATSLAM_ROS_BRIDGE_BRIDGE_H_
#define RATSLAM_ROS_BRIDGE_BRIDGE_H_

#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "absl/status/status.h"

namespace ratslam::ros_bridge {

struct BridgeOptions {
  std::string server = "127.0.0.1:50051";
  std::string access_token;
  std::string tls_ca_file;
  std::string map;
  bool localization = false;
  std::string client_name;
  bool create_if_missing = false;
  // Continue this client's latest session on the map when first connecting (reconnects
  // always resume).
  bool resume = false;
  double reconnect_seconds = 1.0;
  // Frames waiting for the server; beyond it the oldest is dropped (its motion kept).
  size_t max_queued = 4;
  // The experience graph is fetched for on_graph at most this often, after changes.
  double graph_seconds = 1.0;
};

// An image as the wire takes it: a JPEG/PNG file, or rows of raw pixels without padding.
struct BridgeImage {
  enum class Encoding { kJpegOrPng, kGray8, kBgr8, kRgb8 };
  Encoding encoding = Encoding::kJpegOrPng;
  uint32_t width = 0, height = 0;  // raw encodings only
  std::string data;
};

// What the server answered for one frame.
struct BridgePose {
  double stamp = 0;  // the image's stamp, seconds
  uint64_t seq = 0;
  double x = 0, y = 0, theta = 0;  // the experience map's frame
  std::optional<uint64_t> experience;
  enum class Landmark { kNone, kMatched, kCreated } landmark = Landmark::kNone;
  uint64_t landmark_id = 0;
  double distance = 0;
  bool loop_closure = false;
  bool new_experience = false;
};

struct BridgeGraph {
  struct Node {
    uint64_t id;
    double x, y, theta;
  };
  std::vector<Node> experiences;
  std::vector<std::pair<uint64_t, uint64_t>> links;  // from, to
};

struct BridgeCallbacks {
  std::function<void(const BridgePose&)> on_pose;
  std::function<void(const BridgeGraph&)> on_graph;
  // Connections, sessions, errors, reconnects: for the node's log.
  std::function<void(const std::string&)> on_status;
};

// Thread safety: Odometry and Image may be called from any thread (ROS callbacks); the
// callbacks run on the bridge's own thread.
class Bridge {
 public:
  // InvalidArgument for options that cannot work (no map, a bad interval).
  static absl::Status Validate(const BridgeOptions& options);
  Bridge(BridgeOptions options, BridgeCallbacks callbacks);
  ~Bridge();  // ends the session cleanly (the server answers what it has) and stops
  Bridge(const Bridge&) = delete;
  Bridge& operator=(const Bridge&) = delete;

  // A nav_msgs/Odometry message: twist.twist.linear.x, angular.z, its header stamp.
  void Odometry(double stamp, double v_trans, double v_rot);
  // An image with its header stamp; images whose stamp is not after the last one's are
  // dropped (a bag played twice, a clock jump back).
  void Image(double stamp, BridgeImage image);

  struct Counters {
    uint64_t images = 0, answered = 0, dropped = 0, sessions = 0;
  };
  Counters counters() const;

 private:
  struct State;
  std::unique_ptr<State> state_;
};

}  // namespace ratslam::ros_bridge

#endif  // RATSLAM_ROS_BRIDGE_BRIDGE_H_
