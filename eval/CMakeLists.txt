# ratslam_eval: what evaluates the engine offline (datasets, the simulator, metrics, sweeps,
# figures), and the ratslam-eval and ratslam-sim command line tools.
add_library(ratslam_eval
  ate.cc
  clusters.cc
  dataset.cc
  dataset_writer.cc
  odometry.cc
  plots.cc
  offline_run.cc
  place_recognition.cc
  recognition.cc
  rosbag_dataset.cc
  routes.cc
  sim.cc
  sweep.cc
  text_file.cc
  trajectory_io.cc
)
target_link_libraries(ratslam_eval PUBLIC ratslam_core Eigen3::Eigen opencv_core opencv_imgcodecs opencv_imgproc opencv_videoio
  PRIVATE absl::flat_hash_map nlohmann_json::nlohmann_json)
# The plotting script: installed beside the programs (share/ratslam/), or in this tree.
file(RELATIVE_PATH plot_script_from_bin ${CMAKE_INSTALL_FULL_BINDIR} ${CMAKE_INSTALL_FULL_DATADIR}/ratslam/ratslam_plots.py)
target_compile_definitions(ratslam_eval PRIVATE
  RATSLAM_DEFAULT_PLOT_SCRIPT="${CMAKE_CURRENT_SOURCE_DIR}/plots/ratslam_plots.py"
  RATSLAM_INSTALLED_PLOT_SCRIPT="${plot_script_from_bin}")
ratslam_warnings(ratslam_eval)

# ROS 1 bags: the one C++17 file that includes ROS 1's message headers (eval/bag_reader.h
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
target_link_libraries(ratslam_eval PUBLIC ratslam_ros1_bag ratslam_ros2_bag)

# The dataset options of the command-line tools.
add_library(ratslam_dataset_args dataset_args.cc)
target_link_libraries(ratslam_dataset_args PUBLIC ratslam_eval CLI11::CLI11)
ratslam_warnings(ratslam_dataset_args)

add_executable(ratslam-sim ratslam_sim_main.cc)
target_link_libraries(ratslam-sim PRIVATE ratslam_eval CLI11::CLI11 nlohmann_json::nlohmann_json)
ratslam_warnings(ratslam-sim)

add_executable(ratslam-eval ratslam_eval_main.cc)
target_link_libraries(ratslam-eval PRIVATE ratslam_eval ratslam_dataset_args ratslam_storage CLI11::CLI11)
ratslam_warnings(ratslam-eval)
