# ratslam-bench: Google Benchmark programs for the hot paths.
add_executable(ratslam-bench ratslam_bench.cc graph_bench.cc image_bench.cc nordland_bench.cc place_bench.cc rosbag_bench.cc server_bench.cc
  store_bench.cc)
target_link_libraries(ratslam-bench PRIVATE ratslam_sim ratslam_storage ratslam_server ratslam_client benchmark::benchmark)
ratslam_warnings(ratslam-bench)
target_compile_definitions(ratslam-bench PRIVATE RATSLAM_SHARED_DATA_DIR="${RATSLAM_SHARED_DATA_DIR}")
