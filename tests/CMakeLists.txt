# The GoogleTest suite, mirroring the source folders. Tests read real datasets from
# RATSLAM_SHARED_DATA_DIR (../shared/data beside the checkout).
include(GoogleTest)

add_library(ratslam_test_util STATIC test_util.cc)
target_link_libraries(ratslam_test_util PUBLIC ratslam_core GTest::gtest GTest::gmock opencv_core opencv_imgcodecs opencv_videoio)
target_compile_definitions(ratslam_test_util PUBLIC
  RATSLAM_SHARED_DATA_DIR="${RATSLAM_SHARED_DATA_DIR}"
  RATSLAM_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
ratslam_warnings(ratslam_test_util)

function(ratslam_test name)
  add_executable(${name} ${ARGN})
  target_link_libraries(${name} PRIVATE ratslam_test_util ratslam_eval GTest::gtest_main nlohmann_json::nlohmann_json)
  ratslam_warnings(${name})
  gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60)
endfunction()

ratslam_test(core_tests
  core/adaptive_thresholds_test.cc
  core/angles_test.cc
  core/config_files_test.cc
  core/engine_test.cc
  core/experience_map_test.cc
  core/local_view_test.cc
  core/options_test.cc
  core/pose_cells_reference.cc
  core/pose_cells_test.cc
  core/view_preprocessor_test.cc
  core/visual_odometry_test.cc
)
add_library(ratslam_store_test_util STATIC storage/store_test_util.cc)
target_link_libraries(ratslam_store_test_util PUBLIC ratslam_test_util ratslam_storage ratslam_eval SQLite::SQLite3)
ratslam_warnings(ratslam_store_test_util)

target_link_libraries(core_tests PRIVATE hwy::hwy)

ratslam_test(storage_tests
  storage/crash_test.cc
  storage/resume_test.cc
  storage/sqlite_map_store_test.cc
)
target_link_libraries(storage_tests PRIVATE ratslam_store_test_util)

# The part of gRPC's reflection protocol the server tests speak.
add_subdirectory(proto)

ratslam_test(server_tests
  server/crash_consistency_test.cc
  server/frames_test.cc
  server/hostile_client_test.cc
  server/registry_test.cc
  server/server_test.cc
)
target_link_libraries(server_tests PRIVATE ratslam_store_test_util ratslam_server ratslam_client)
# The crash harness runs the real server program.
target_compile_definitions(server_tests PRIVATE RATSLAM_SERVER_BINARY="$<TARGET_FILE:ratslam-server>")
add_dependencies(server_tests ratslam-server)

# Lists a running server's services through gRPC reflection. A program of its own: gRPC's
# reflection library, which the server links, already holds these message types.
add_executable(reflection_probe server/reflection_probe.cc)
target_link_libraries(reflection_probe PRIVATE ratslam_test_reflection_proto)
ratslam_warnings(reflection_probe)

# ratslam-server, ratslam-client and reflection, as programs, end to end.
add_test(NAME RatslamServer.ProgramsEndToEnd
         COMMAND sh ${CMAKE_CURRENT_SOURCE_DIR}/server/server_cli_test.sh $<TARGET_FILE:ratslam-server>
                 $<TARGET_FILE:ratslam-client> $<TARGET_FILE:ratslam-map> $<TARGET_FILE:reflection_probe>
                 $<TARGET_FILE:ratslam-sim>
                 ${PROJECT_SOURCE_DIR}/config/sim_loop.pbtxt ${CMAKE_CURRENT_BINARY_DIR}/server_cli)
set_tests_properties(RatslamServer.ProgramsEndToEnd PROPERTIES PASS_REGULAR_EXPRESSION "ratslam-server works")

# 16 streams on 4 maps against the server program (docs/reliability.md reports its figures).
add_test(NAME RatslamServer.LoadTest16StreamsOn4Maps
         COMMAND sh ${CMAKE_CURRENT_SOURCE_DIR}/server/load_test.sh $<TARGET_FILE:ratslam-server>
                 $<TARGET_FILE:ratslam-load> $<TARGET_FILE:ratslam-map> ${PROJECT_SOURCE_DIR}/config/sim_loop.pbtxt
                 ${CMAKE_CURRENT_BINARY_DIR}/load_test)
set_tests_properties(RatslamServer.LoadTest16StreamsOn4Maps PROPERTIES PASS_REGULAR_EXPRESSION "load held"
                     RUN_SERIAL TRUE)

ratslam_test(eval_tests
  eval/adaptive_end_to_end_test.cc
  eval/ate_test.cc
  eval/clusters_test.cc
  eval/dataset_test.cc
  eval/offline_run_test.cc
  eval/sim_test.cc
  eval/sweep_test.cc
  eval/trajectory_io_test.cc
)
target_link_libraries(eval_tests PRIVATE ratslam_dataset_args)

# The README's main command, end to end, and its error path.
add_test(NAME RatslamEval.RunsTheSimulatedDemo
         COMMAND ratslam-eval run --config ${PROJECT_SOURCE_DIR}/config/sim_loop.pbtxt --every 100)
set_tests_properties(RatslamEval.RunsTheSimulatedDemo PROPERTIES
  PASS_REGULAR_EXPRESSION "map statistics.*landmarks.*thresholds.*final map, as kept")
file(WRITE ${CMAKE_CURRENT_BINARY_DIR}/bad_options.pbtxt "local_view { vt_shift_match: -3 }\n")
add_test(NAME RatslamEval.RejectsABadConfigNamingTheKey
         COMMAND ratslam-eval run --config ${CMAKE_CURRENT_BINARY_DIR}/bad_options.pbtxt)
set_tests_properties(RatslamEval.RejectsABadConfigNamingTheKey PROPERTIES
  PASS_REGULAR_EXPRESSION "bad_options.pbtxt: local_view.vt_shift_match must be in")

# `ratslam-eval ate` on the shared trajectories (skipped where the datasets are absent).
set(trajectories ${RATSLAM_SHARED_DATA_DIR}/trajectories)
if(EXISTS ${trajectories}/KITTI_00_gt.txt)
  add_test(NAME RatslamEval.AteKittiSim3Json
           COMMAND ratslam-eval ate --gt ${trajectories}/KITTI_00_gt.txt --est ${trajectories}/KITTI_00_ORB.txt
                   --align sim3 --json)
  set_tests_properties(RatslamEval.AteKittiSim3Json PROPERTIES
    PASS_REGULAR_EXPRESSION "\"n\": 4541, \"rmse\": 0\\.9377090")
  add_test(NAME RatslamEval.AteTumTable
           COMMAND ratslam-eval ate --gt ${trajectories}/fr2_desk_groundtruth.txt
                   --est ${trajectories}/fr2_desk_ORB.txt --max-dt 0.01)
  set_tests_properties(RatslamEval.AteTumTable PROPERTIES
    PASS_REGULAR_EXPRESSION "pairs +2174 of 20956 ground-truth.*rmse +0\\.00811898")
endif()

# ratslam-sim on the real KITTI 00 route, read back by ratslam-eval.
if(EXISTS ${RATSLAM_SHARED_DATA_DIR}/kitti_poses/00.txt)
  add_test(NAME RatslamSim.KittiRouteRendersAndRuns
           COMMAND sh -c "$<TARGET_FILE:ratslam-sim> --route kitti:${RATSLAM_SHARED_DATA_DIR}/kitti_poses/00.txt --count 60 --quiet --out ${CMAKE_CURRENT_BINARY_DIR}/sim_kitti00 && $<TARGET_FILE:ratslam-eval> run --dataset ${CMAKE_CURRENT_BINARY_DIR}/sim_kitti00 --config ${PROJECT_SOURCE_DIR}/config/kitti_one_threshold.pbtxt --every 0 --quiet")
  set_tests_properties(RatslamSim.KittiRouteRendersAndRuns PROPERTIES
    PASS_REGULAR_EXPRESSION "folder dataset .*60 frames, its own odometry, with ground truth.*odometry alone")
endif()

# The figures (matplotlib): a run with --out draws its trajectory and cluster histograms,
# and `plot picture` draws Fig. 2 from 3x1 views.
set(figures ${CMAKE_CURRENT_BINARY_DIR}/figures)
add_test(NAME RatslamEval.RunDrawsItsFigures
         COMMAND sh -c "rm -rf ${figures} && $<TARGET_FILE:ratslam-eval> run --config ${PROJECT_SOURCE_DIR}/config/sim_loop.pbtxt --every 0 --quiet --out ${figures} && for f in trajectory.png clusters.png; do head -c 8 ${figures}/$f | od -c | grep -q 'P   N   G' || { echo missing $f; exit 1; }; done && echo figures drawn")
set_tests_properties(RatslamEval.RunDrawsItsFigures PROPERTIES PASS_REGULAR_EXPRESSION "figures drawn")
file(WRITE ${CMAKE_CURRENT_BINARY_DIR}/picture_options.pbtxt
     "local_view { template_x_size: 3 template_y_size: 1 vt_shift_match: 0 vt_normalisation: 0.4 vt_create_threshold: 0.09 vt_recognize_threshold: 0.04 }\n")
add_test(NAME RatslamEval.DrawsTheClusterPicture
         COMMAND sh -c "$<TARGET_FILE:ratslam-eval> clusters --config ${CMAKE_CURRENT_BINARY_DIR}/picture_options.pbtxt --quiet --points ${CMAKE_CURRENT_BINARY_DIR}/points.csv && $<TARGET_FILE:ratslam-eval> plot picture ${CMAKE_CURRENT_BINARY_DIR}/points.csv --out ${CMAKE_CURRENT_BINARY_DIR}/picture.png && head -c 8 ${CMAKE_CURRENT_BINARY_DIR}/picture.png | od -c | grep -q 'P   N   G' && echo picture drawn")
set_tests_properties(RatslamEval.DrawsTheClusterPicture PROPERTIES PASS_REGULAR_EXPRESSION "picture drawn")
add_test(NAME RatslamEval.ThresholdOverridesAreValidated
         COMMAND ratslam-eval run --config ${PROJECT_SOURCE_DIR}/config/sim_loop.pbtxt --s-c 0.02 --every 0)
set_tests_properties(RatslamEval.ThresholdOverridesAreValidated PROPERTIES
  PASS_REGULAR_EXPRESSION "with the thresholds given: local_view.vt_recognize_threshold \\(s_m = 0.03\\) must not exceed")

# ratslam-eval run --db and every ratslam-map subcommand on a real database file.
add_test(NAME RatslamMap.CommandLineEndToEnd
         COMMAND sh ${CMAKE_CURRENT_SOURCE_DIR}/storage/ratslam_map_cli_test.sh $<TARGET_FILE:ratslam-eval>
                 $<TARGET_FILE:ratslam-map> ${PROJECT_SOURCE_DIR}/config/sim_loop.pbtxt
                 ${CMAKE_CURRENT_BINARY_DIR}/ratslam_map_cli)
set_tests_properties(RatslamMap.CommandLineEndToEnd PROPERTIES PASS_REGULAR_EXPRESSION "ratslam-map works")

add_test(NAME Docker.PackagesMatchCiAndTheImageIsSound
         COMMAND sh ${CMAKE_CURRENT_SOURCE_DIR}/docker_packages_test.sh ${PROJECT_SOURCE_DIR})
set_tests_properties(Docker.PackagesMatchCiAndTheImageIsSound PROPERTIES PASS_REGULAR_EXPRESSION "docker files agree")
