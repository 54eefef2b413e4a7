# ratslam_eval: what evaluates the engine offline (metrics, sweeps, figures), and the
# ratslam-eval command line tool.
add_library(ratslam_eval
  clusters.cc
  plots.cc
  offline_run.cc
  place_recognition.cc
  recognition.cc
  sweep.cc
)
target_link_libraries(ratslam_eval PUBLIC ratslam_core ratslam_dataset ratslam_ate Eigen3::Eigen
  PRIVATE absl::flat_hash_map nlohmann_json::nlohmann_json)
# The plotting script: installed beside the programs (share/ratslam/), or in this tree.
file(RELATIVE_PATH plot_script_from_bin ${CMAKE_INSTALL_FULL_BINDIR} ${CMAKE_INSTALL_FULL_DATADIR}/ratslam/ratslam_plots.py)
target_compile_definitions(ratslam_eval PRIVATE
  RATSLAM_DEFAULT_PLOT_SCRIPT="${CMAKE_CURRENT_SOURCE_DIR}/plots/ratslam_plots.py"
  RATSLAM_INSTALLED_PLOT_SCRIPT="${plot_script_from_bin}")
ratslam_warnings(ratslam_eval)

# Absolute trajectory error on its own: ratslam-client reports it without the rest.
add_library(ratslam_ate ate.cc)
target_link_libraries(ratslam_ate PUBLIC ratslam_core ratslam_dataset Eigen3::Eigen)
ratslam_warnings(ratslam_ate)

add_executable(ratslam-eval ratslam_eval_main.cc eval_command.cc cmd_ate.cc cmd_clusters.cc cmd_places.cc cmd_plot.cc
  cmd_recognition.cc cmd_run.cc cmd_sweep.cc)
target_link_libraries(ratslam-eval PRIVATE ratslam_eval ratslam_sim ratslam_dataset_args ratslam_storage CLI11::CLI11)
ratslam_warnings(ratslam-eval)
