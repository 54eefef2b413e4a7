// ratslam-ros-bridge: a ROS 1 node that streams a robot's camera and odometry to a
// ratslam-server map as one session and publishes what comes back (docs/ros.md).
//
//   ratslam-ros-bridge _server:=127.0.0.1:50051 _map:=campus _topic_root:=irat_red
//
// Subscribes (under ~topic_root, as OpenRatSLAM's nodes do):
//   <root>/camera/image/compressed  sensor_msgs/CompressedImage (JPEG, PNG); with
//                                   _image_transport:=raw, <root>/camera/image (sensor_msgs/Image:
//                                   mono8, bgr8, rgb8)
//   <root>/odom                     nav_msgs/Odometry (twist.linear.x, twist.angular.z)
// Publishes:
//   <root>/ExperienceMap/RobotPose  geometry_msgs/PoseStamped, each frame's pose (as OpenRatSLAM)
//   <root>/ExperienceMap/RobotOdom  nav_msgs/Odometry, the same pose with the frame's experience
//   <root>/ExperienceMap/MapMarker  visualization_msgs/MarkerArray: experiences, links, the robot
//   <root>/LocalView/Landmark       std_msgs/String, one JSON line per frame's landmark decision
//
// The one C++17 file of the bridge (ROS 1's message headers do not compile as C++20); the
// session, pairing and reconnection are ros_bridge/bridge.h's.
#include <geometry_msgs/PoseStamped.h>
#include <nav_msgs/Odometry.h>
#include <ros/ros.h>
#include <sensor_msgs/CompressedImage.h>
#include <sensor_msgs/Image.h>
#include <std_msgs/String.h>
#include <visualization_msgs/MarkerArray.h>

#include <unistd.h>
#include <cctype>
#include <cmath>
#include <fstream>
#include <iterator>
#include <cstdio>
#include <string>

#include "ros_bridge/bridge.h"

namespace {

using ratslam::ros_bridge::Bridge;
using ratslam::ros_bridge::BridgeGraph;
using ratslam::ros_bridge::BridgeImage;
using ratslam::ros_bridge::BridgeOptions;
using ratslam::ros_bridge::BridgePose;

// "/<root>/<suffix>" with the root's slashes cleaned, as ROS resolves it.
std::string Under(std::string root, const std::string& suffix) {
  while (!root.empty() && root.back() == '/') root.pop_back();
  while (!root.empty() && root.front() == '/') root.erase(0, 1);
  return root.empty() ? "/" + suffix : "/" + root + "/" + suffix;
}

geometry_msgs::Quaternion Yaw(double theta) {
  geometry_msgs::Quaternion q;
  q.z = std::sin(theta / 2);
  q.w = std::cos(theta / 2);
  return q;
}

int ChannelsOf(const std::string& encoding) {
  if (encoding == "mono8") return 1;
  if (encoding == "bgr8" || encoding == "rgb8") return 3;
  return 0;
}

struct Publishers {
  ros::Publisher pose, odom, markers, landmark;
  std::string frame_id;

  void Pose(const BridgePose& p) const {
    geometry_msgs::PoseStamped stamped;
    stamped.header.stamp.fromSec(p.stamp);
    stamped.header.frame_id = frame_id;
    stamped.pose.position.x = p.x;
    stamped.pose.position.y = p.y;
    stamped.pose.orientation = Yaw(p.theta);
    pose.publish(stamped);

    nav_msgs::Odometry odometry;
    odometry.header = stamped.header;
    odometry.child_frame_id = p.experience ? "experience_" + std::to_string(*p.experience) : "";
    odometry.pose.pose = stamped.pose;
    odom.publish(odometry);

    const char* kind = p.landmark == BridgePose::Landmark::kCreated   ? "created"
                       : p.landmark == BridgePose::Landmark::kMatched ? "matched"
                                                                      : "none";
    char line[256];
    std::snprintf(line, sizeof line,
                  "{\"seq\": %llu, \"stamp\": %.9f, \"landmark\": \"%s\", \"id\": %llu, \"distance\": %.6g, "
                  "\"experience\": %lld, \"new_experience\": %s, \"loop_closure\": %s}",
                  static_cast<unsigned long long>(p.seq), p.stamp, kind, static_cast<unsigned long long>(p.landmark_id),
                  std::isfinite(p.distance) ? p.distance : -1.0,
                  p.experience ? static_cast<long long>(*p.experience) : -1LL, p.new_experience ? "true" : "false",
                  p.loop_closure ? "true" : "false");
    std_msgs::String event;
    event.data = line;
    landmark.publish(event);
  }

  void Graph(const BridgeGraph& g) const {
    visualization_msgs::MarkerArray array;
    visualization_msgs::Marker nodes;
    nodes.header.stamp = ros::Time::now();
    nodes.header.frame_id = frame_id;
    nodes.ns = "experiences";
    nodes.id = 0;
    nodes.type = visualization_msgs::Marker::SPHERE_LIST;
    nodes.action = visualization_msgs::Marker::ADD;
    nodes.pose.orientation.w = 1;
    nodes.scale.x = nodes.scale.y = nodes.scale.z = 0.5;
    nodes.color.g = 0.6f;
    nodes.color.b = 1.0f;
    nodes.color.a = 1.0f;
    std::vector<geometry_msgs::Point> where(g.experiences.size());
    for (const BridgeGraph::Node& n : g.experiences) {
      geometry_msgs::Point point;
      point.x = n.x;
      point.y = n.y;
      nodes.points.push_back(point);
      if (n.id < where.size()) where[n.id] = point;
    }
    visualization_msgs::Marker links = nodes;
    links.ns = "links";
    links.type = visualization_msgs::Marker::LINE_LIST;
    links.scale.x = 0.1;
    links.scale.y = links.scale.z = 0;
    links.color.r = 0.2f;
    links.color.g = 0.2f;
    links.color.b = 0.2f;
    links.points.clear();
    for (const auto& [from, to] : g.links) {
      if (from >= where.size() || to >= where.size()) continue;
      links.points.push_back(where[from]);
      links.points.push_back(where[to]);
    }
    array.markers.push_back(nodes);
    array.markers.push_back(links);
    markers.publish(array);
  }
};

}  // namespace

constexpr char kUsage[] = R"(ratslam-ros-bridge: a ROS 1 node that streams a robot's camera and odometry to a
ratslam-server map as one session, and publishes what comes back (docs/ros.md).

Usage: ratslam-ros-bridge [_param:=value ...]     (needs a running roscore)
  e.g. ratslam-ros-bridge _server:=127.0.0.1:50051 _map:=campus _topic_root:=irat_red

Private parameters (default):
  _server             the server, HOST:PORT (127.0.0.1:50051)
  _map                the map to stream to (required)
  _mode               mapping or localization (mapping)
  _client_name        the session's client name (the node's name)
  _token_file         a file holding the access token (none)
  _tls_ca_file        TLS: the PEM of the server's certificate authority (none: plaintext)
  _create_if_missing  create the map if there is none (false)
  _resume             continue this client's last saved session (false)
  _reconnect_seconds  wait between reconnections
  _graph_seconds      how often the map's markers are published
  _max_queued         frames queued while the server is slow, then dropped (4)
  _topic_root         OpenRatSLAM's topic_root (none)
  _image_transport    compressed or raw (compressed)
  _frame_id           the frame of the published poses (map)

Subscribes (under topic_root): camera/image/compressed (or camera/image with raw), odom.
Publishes: ExperienceMap/RobotPose, ExperienceMap/RobotOdom, ExperienceMap/MapMarker,
LocalView/Landmark.

Options: --help (this text), --version.
)";

int main(int argc, char** argv) {
  // Before ros::init, which would look for a master first.
  for (int i = 1; i < argc; ++i) {
    const std::string arg = argv[i];
    if (arg == "--help" || arg == "-h") {
      std::fputs(kUsage, stdout);
      return 0;
    }
    if (arg == "--version") {
      std::puts("ratslam-ros-bridge " RATSLAM_VERSION);
      return 0;
    }
  }
  // rosconsole writes to stdout, which a redirect to a file makes block-buffered: a log
  // would show nothing until the node exits. A line at a time, as on a terminal.
  std::setvbuf(stdout, nullptr, _IOLBF, 0);
  ros::init(argc, argv, "ratslam_ros_bridge");
  ros::NodeHandle node, params("~");
  BridgeOptions options;
  std::string topic_root, image_transport, mode;
  int max_queued = 4;
  params.param<std::string>("server", options.server, options.server);
  params.param<std::string>("map", options.map, "");
  params.param<std::string>("mode", mode, "mapping");
  params.param<std::string>("client_name", options.client_name, ros::this_node::getName());
  // A file, not a parameter: any node can read the parameter server.
  std::string token_file;
  params.param<std::string>("token_file", token_file, "");
  params.param<std::string>("tls_ca_file", options.tls_ca_file, "");
  params.param<bool>("create_if_missing", options.create_if_missing, false);
  params.param<bool>("resume", options.resume, false);
  params.param<double>("reconnect_seconds", options.reconnect_seconds, options.reconnect_seconds);
  params.param<double>("graph_seconds", options.graph_seconds, options.graph_seconds);
  params.param<int>("max_queued", max_queued, max_queued);
  params.param<std::string>("topic_root", topic_root, "");
  params.param<std::string>("image_transport", image_transport, "compressed");
  Publishers publishers;
  params.param<std::string>("frame_id", publishers.frame_id, "map");
  if (mode != "mapping" && mode != "localization") {
    ROS_FATAL("~mode is \"%s\"; expected mapping or localization", mode.c_str());
    return 2;
  }
  if (image_transport != "compressed" && image_transport != "raw") {
    ROS_FATAL("~image_transport is \"%s\"; expected compressed or raw", image_transport.c_str());
    return 2;
  }
  if (!token_file.empty()) {
    std::ifstream in(token_file);
    std::string token((std::istreambuf_iterator<char>(in)), {});
    while (!token.empty() && std::isspace(static_cast<unsigned char>(token.back()))) token.pop_back();
    if (!in || token.empty()) {
      ROS_FATAL("~token_file %s cannot be read or is empty", token_file.c_str());
      return 2;
    }
    options.access_token = std::move(token);
  }
  options.localization = mode == "localization";
  options.max_queued = max_queued > 0 ? static_cast<size_t>(max_queued) : 0;
  if (absl::Status s = Bridge::Validate(options); !s.ok()) {
    ROS_FATAL("%s", std::string(s.message()).c_str());
    return 2;
  }

  publishers.pose = node.advertise<geometry_msgs::PoseStamped>(Under(topic_root, "ExperienceMap/RobotPose"), 10);
  publishers.odom = node.advertise<nav_msgs::Odometry>(Under(topic_root, "ExperienceMap/RobotOdom"), 10);
  publishers.markers =
      node.advertise<visualization_msgs::MarkerArray>(Under(topic_root, "ExperienceMap/MapMarker"), 1, true);
  publishers.landmark = node.advertise<std_msgs::String>(Under(topic_root, "LocalView/Landmark"), 10);

  ratslam::ros_bridge::BridgeCallbacks callbacks;
  callbacks.on_pose = [&publishers](const BridgePose& p) { publishers.Pose(p); };
  callbacks.on_graph = [&publishers](const BridgeGraph& g) { publishers.Graph(g); };
  callbacks.on_status = [](const std::string& text) { ROS_INFO("%s", text.c_str()); };
  Bridge bridge(options, callbacks);

  const std::string odom_topic = Under(topic_root, "odom");
  ros::Subscriber odom =
      node.subscribe<nav_msgs::Odometry>(odom_topic, 100, [&bridge](const nav_msgs::OdometryConstPtr& m) {
        bridge.Odometry(m->header.stamp.toSec(), m->twist.twist.linear.x, m->twist.twist.angular.z);
      });
  ros::Subscriber images;
  std::string image_topic = Under(topic_root, "camera/image");
  if (image_transport == "compressed") {
    image_topic += "/compressed";
    images = node.subscribe<sensor_msgs::CompressedImage>(image_topic, 4,
                                                          [&bridge](const sensor_msgs::CompressedImageConstPtr& m) {
                                                            BridgeImage image;
                                                            image.encoding = BridgeImage::Encoding::kJpegOrPng;
                                                            image.data.assign(m->data.begin(), m->data.end());
                                                            bridge.Image(m->header.stamp.toSec(), std::move(image));
                                                          });
  } else {
    images = node.subscribe<sensor_msgs::Image>(image_topic, 4, [&bridge](const sensor_msgs::ImageConstPtr& m) {
      const int channels = ChannelsOf(m->encoding);
      const size_t row = static_cast<size_t>(m->width) * static_cast<size_t>(channels);
      if (channels == 0 || m->step < row || m->data.size() < static_cast<size_t>(m->step) * m->height) {
        ROS_WARN_THROTTLE(10, "image %ux%u \"%s\" (step %u, %zu bytes) dropped: mono8, bgr8 and rgb8 are read",
                          m->width, m->height, m->encoding.c_str(), m->step, m->data.size());
        return;
      }
      BridgeImage image;
      image.encoding = channels == 1           ? BridgeImage::Encoding::kGray8
                       : m->encoding == "rgb8" ? BridgeImage::Encoding::kRgb8
                                               : BridgeImage::Encoding::kBgr8;
      image.width = m->width;
      image.height = m->height;
      image.data.resize(row * m->height);
      for (uint32_t y = 0; y < m->height; ++y) {
        std::copy_n(m->data.begin() + static_cast<std::ptrdiff_t>(y * m->step), row,
                    image.data.begin() + static_cast<std::ptrdiff_t>(y * row));
      }
      bridge.Image(m->header.stamp.toSec(), std::move(image));
    });
  }
  ROS_INFO("bridging %s and %s to map '%s' on %s (%s)", image_topic.c_str(), odom_topic.c_str(), options.map.c_str(),
           options.server.c_str(), mode.c_str());
  ros::spin();
  const Bridge::Counters c = bridge.counters();
  ROS_INFO("%llu images, %llu answered, %llu dropped, %llu sessions", static_cast<unsigned long long>(c.images),
           static_cast<unsigned long long>(c.answered), static_cast<unsigned long long>(c.dropped),
           static_cast<unsigned long long>(c.sessions));
  return 0;
}
