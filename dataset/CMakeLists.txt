# ratslam_dataset: datasets behind one reader interface (KITTI, TUM RGB-D, image folders,
# videos, Nordland, ROS bags), the image-folder writer and the trajectory formats: what
# the tools, the simulator and the evaluation read and write.
add_library(ratslam_dataset
  dataset.cc
  dataset_writer.cc
  odometry.cc
  rosbag_dataset.cc
  text_file.cc
  trajectory_io.cc
)
target_link_libraries(ratslam_dataset PUBLIC ratslam_core Eigen3::Eigen opencv_core opencv_imgcodecs opencv_imgproc
  opencv_videoio)
ratslam_warnings(ratslam_dataset)

# ROS 1 bags: the one C++17 file that includes ROS 1's message headers (dataset/bag_reader.h
# says why), or the stand-in that names the packages to install.
# The images of both kinds of bag.
add_library(ratslam_bag_image STATIC bag_image.cc)
target_link_libraries(ratslam_bag_image PUBLIC absl::status absl::statusor opencv_core
  PRIVATE absl::strings opencv_imgcodecs opencv_imgproc)
target_include_directories(ratslam_bag_image PUBLIC ${PROJECT_SOURCE_DIR})
ratslam_warnings(ratslam_bag_image)
if(RATSLAM_HAVE_ROS1)
  find_package(BZip2 REQUIRED)
  add_library(ratslam_ros1_bag STATIC ros1_bag.cc ros1_bag_layout.cc)
  set_target_properties(ratslam_ros1_bag PROPERTIES CXX_STANDARD 17)
  target_link_libraries(ratslam_ros1_bag PUBLIC absl::status absl::statusor opencv_core
    PRIVATE ratslam::ros1_bag_deps ratslam_bag_image absl::strings absl::flat_hash_map absl::flat_hash_set BZip2::BZip2)
else()
  add_library(ratslam_ros1_bag STATIC ros1_bag_missing.cc)
  target_link_libraries(ratslam_ros1_bag PUBLIC absl::status absl::statusor opencv_core)
endif()
target_include_directories(ratslam_ros1_bag PUBLIC ${PROJECT_SOURCE_DIR})
ratslam_warnings(ratslam_ros1_bag)
# ROS 2 bags (rosbag2's SQLite storage, CDR messages), or the stand-in.
if(RATSLAM_HAVE_ROS2_BAG)
  add_library(ratslam_ros2_bag STATIC ros2_bag.cc)
  target_link_libraries(ratslam_ros2_bag PUBLIC absl::status absl::statusor opencv_core
    PRIVATE ratslam_bag_image absl::strings absl::cleanup SQLite::SQLite3 fastcdr yaml-cpp)
else()
  add_library(ratslam_ros2_bag STATIC ros2_bag_missing.cc)
  target_link_libraries(ratslam_ros2_bag PUBLIC absl::status absl::statusor opencv_core)
endif()
target_include_directories(ratslam_ros2_bag PUBLIC ${PROJECT_SOURCE_DIR})
ratslam_warnings(ratslam_ros2_bag)
target_link_libraries(ratslam_dataset PUBLIC ratslam_ros1_bag ratslam_ros2_bag)
