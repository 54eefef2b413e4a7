# ratslam-bench: Google Benchmark programs for the hot paths.
add_executable(ratslam-bench ratslam_bench.cc graph_bench.cc image_bench.cc nordland_bench.cc place_bench.cc rosbag_bench.cc server_bench.cc
  store_bench.cc)
target_link_libraries(ratslam-bench PRIVATE ratslam_sim ratslam_storage ratslam_server ratslam_client benchmark::benchmark)
ratslam_warnings(ratslam-bench)
target_compile_definitions(ratslam-bench PRIVATE RATSLAM_SHARED_DATA_DIR="${RATSLAM_SHARED_DATA_DIR}")

# The figure of what grows with the map (docs/performance.md), drawn from this program's
# JSON at the smallest size; a JSON without those benchmarks names what it looked for.
if(RATSLAM_BUILD_TESTS)
  set(growth ${CMAKE_CURRENT_BINARY_DIR}/growth)
  set(plots ${PROJECT_SOURCE_DIR}/eval/plots/ratslam_plots.py)
  ratslam_output_test(Bench.DrawsWhatGrowsWithTheMap 0 "growth drawn"
    sh -c "rm -f ${growth}.json ${growth}.png && $<TARGET_FILE:ratslam-bench> --benchmark_filter='^BM_Relax/1000$|^BM_RelaxAround/experiences:1000/survey:0/region:256$|^BM_PlaceLocaliseFrame/1000$' --benchmark_min_time=0.01 --benchmark_out=${growth}.json > /dev/null && /usr/bin/python3 ${plots} growth ${growth}.json ${growth}.png --budget-ms 0.5 && head -c 8 ${growth}.png | od -c | grep -q 'P   N   G' && echo growth drawn")
  file(WRITE ${growth}_empty.json "{\"benchmarks\": []}\n")
  ratslam_output_test(Bench.GrowthNamesTheBenchmarksItLookedFor fail "no benchmark of BM_Relax, BM_RelaxAround"
    /usr/bin/python3 ${plots} growth ${growth}_empty.json ${growth}_empty.png)
endif()
