# ratslam-ros-bridge: a ROS 1 node in front of ratslam-server (docs/ros.md). The session,
# pairing and reconnection (bridge.cc, C++20, no ROS) and the node (C++17: ROS 1's message
# headers do not compile as C++20).
add_library(ratslam_ros_bridge STATIC bridge.cc)
target_link_libraries(ratslam_ros_bridge PUBLIC absl::status PRIVATE ratslam_client absl::strings absl::str_format)
target_include_directories(ratslam_ros_bridge PUBLIC ${PROJECT_SOURCE_DIR})
ratslam_warnings(ratslam_ros_bridge)

add_executable(ratslam-ros-bridge ratslam_ros_bridge_main.cc)
set_target_properties(ratslam-ros-bridge PROPERTIES CXX_STANDARD 17)
target_link_libraries(ratslam-ros-bridge PRIVATE ratslam_ros_bridge PkgConfig::RATSLAM_ROSCPP)
ratslam_warnings(ratslam-ros-bridge)
