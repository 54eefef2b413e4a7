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
  recognition.cc
  routes.cc
  sim.cc
  sweep.cc
  text_file.cc
  trajectory_io.cc
)
target_link_libraries(ratslam_eval PUBLIC ratslam_core Eigen3::Eigen opencv_core opencv_imgcodecs opencv_imgproc opencv_videoio
  PRIVATE nlohmann_json::nlohmann_json)
target_compile_definitions(ratslam_eval PRIVATE
  RATSLAM_DEFAULT_PLOT_SCRIPT="${CMAKE_CURRENT_SOURCE_DIR}/plots/ratslam_plots.py")
ratslam_warnings(ratslam_eval)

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
