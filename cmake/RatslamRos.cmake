# Debian 12's ROS 1 libraries for reading bags (scripts/debian-packages-ros.txt). Optional:
# without them the tools say which packages to install when given a bag.
#
# Defines RATSLAM_HAVE_ROS1 and, when found, the interface target ratslam::ros1_bag_deps.
# pkg-config cannot resolve rosbag_storage.pc: it requires `pluginlib`, and Debian's
# pluginlib is ROS 2's (ament, no .pc file, headers one folder deeper). So librosbag_storage
# is found by hand, with the include folders of ROS 2's pluginlib and what it includes.
option(RATSLAM_WITH_ROS "Read ROS 1 and ROS 2 bags where their Debian packages are installed" ON)
find_package(PkgConfig QUIET)
set(RATSLAM_HAVE_ROS1 OFF)
if(RATSLAM_WITH_ROS AND PKG_CONFIG_FOUND)
  pkg_check_modules(RATSLAM_ROS1 QUIET IMPORTED_TARGET roscpp_serialization rostime cpp_common console_bridge roslz4)
endif()
find_library(RATSLAM_ROSBAG_STORAGE_LIBRARY rosbag_storage)
find_library(RATSLAM_BOOST_FILESYSTEM_LIBRARY boost_filesystem)
find_path(RATSLAM_ROS1_PLUGINLIB_DIR pluginlib/class_loader.hpp PATH_SUFFIXES pluginlib)
find_path(RATSLAM_ROS1_MSGS_DIR NAMES sensor_msgs/CompressedImage.h nav_msgs/Odometry.h)
set(ros1_include_dirs)
foreach(package class_loader rcpputils rcutils ament_index_cpp)
  find_path(RATSLAM_ROS1_${package}_DIR ${package} PATH_SUFFIXES ${package})
  list(APPEND ros1_include_dirs ${RATSLAM_ROS1_${package}_DIR})
endforeach()
if(NOT RATSLAM_WITH_ROS)
  message(STATUS "ROS 1 bags: off (RATSLAM_WITH_ROS=OFF)")
elseif(RATSLAM_ROS1_FOUND AND RATSLAM_ROSBAG_STORAGE_LIBRARY AND RATSLAM_BOOST_FILESYSTEM_LIBRARY
   AND RATSLAM_ROS1_PLUGINLIB_DIR AND RATSLAM_ROS1_MSGS_DIR AND RATSLAM_ROS1_class_loader_DIR
   AND RATSLAM_ROS1_rcpputils_DIR AND RATSLAM_ROS1_rcutils_DIR AND RATSLAM_ROS1_ament_index_cpp_DIR)
  set(RATSLAM_HAVE_ROS1 ON)
  add_library(ratslam_ros1_bag_deps INTERFACE)
  # SYSTEM: our warning flags are for our code, not ROS's headers.
  target_include_directories(ratslam_ros1_bag_deps SYSTEM INTERFACE ${RATSLAM_ROS1_PLUGINLIB_DIR} ${ros1_include_dirs})
  target_link_libraries(ratslam_ros1_bag_deps INTERFACE ${RATSLAM_ROSBAG_STORAGE_LIBRARY} PkgConfig::RATSLAM_ROS1
                        ${RATSLAM_BOOST_FILESYSTEM_LIBRARY})
  add_library(ratslam::ros1_bag_deps ALIAS ratslam_ros1_bag_deps)
  message(STATUS "ROS 1 bags: librosbag_storage found; ratslam-eval and ratslam-client read .bag files")
else()
  message(STATUS "ROS 1 bags: librosbag-storage-dev, libsensor-msgs-dev or libnav-msgs-dev missing "
                 "(scripts/debian-packages-ros.txt); the tools will not read .bag files")
endif()

# ROS 2 bags need no ROS at all: rosbag2's default storage is SQLite (which the project
# uses anyway), its messages CDR (eProsima's libfastcdr), its metadata YAML (yaml-cpp).
find_package(fastcdr CONFIG QUIET)
find_package(yaml-cpp CONFIG QUIET)
if(RATSLAM_WITH_ROS AND fastcdr_FOUND AND yaml-cpp_FOUND)
  set(RATSLAM_HAVE_ROS2_BAG ON)
  message(STATUS "ROS 2 bags: libfastcdr and yaml-cpp found; the tools read rosbag2 folders")
else()
  set(RATSLAM_HAVE_ROS2_BAG OFF)
  message(STATUS "ROS 2 bags: libfastcdr-dev or libyaml-cpp-dev missing (scripts/debian-packages-ros.txt), or "
                 "RATSLAM_WITH_ROS=OFF; the tools will not read rosbag2 folders")
endif()

# The ROS 1 bridge node (ros_bridge/): roscpp and the message packages it publishes.
set(RATSLAM_HAVE_ROS1_NODE OFF)
if(RATSLAM_HAVE_ROS1)
  pkg_check_modules(RATSLAM_ROSCPP QUIET IMPORTED_TARGET roscpp)
  find_path(RATSLAM_ROS1_NODE_MSGS_DIR NAMES visualization_msgs/MarkerArray.h geometry_msgs/PoseStamped.h
            std_msgs/String.h)
  if(RATSLAM_ROSCPP_FOUND AND RATSLAM_ROS1_NODE_MSGS_DIR)
    set(RATSLAM_HAVE_ROS1_NODE ON)
    message(STATUS "ROS 1 node: roscpp found; building ratslam-ros-bridge")
  else()
    message(STATUS "ROS 1 node: libroscpp-dev, libgeometry-msgs-dev or libvisualization-msgs-dev missing "
                   "(scripts/debian-packages-ros.txt); ratslam-ros-bridge is not built")
  endif()
endif()
