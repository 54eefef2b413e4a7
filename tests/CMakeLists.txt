# The GoogleTest suite, mirroring the source folders. Tests read real datasets from
# RATSLAM_SHARED_DATA_DIR (../shared/data beside the checkout).
include(GoogleTest)

# What every test binary uses: data paths, images held in memory, the status and pose
# matchers. The core and GoogleTest only: core_tests links nothing else.
add_library(ratslam_test_util STATIC test_util.cc)
target_link_libraries(ratslam_test_util PUBLIC ratslam_core GTest::gtest GTest::gmock PRIVATE Eigen3::Eigen)
target_compile_definitions(ratslam_test_util PUBLIC
  RATSLAM_SHARED_DATA_DIR="${RATSLAM_SHARED_DATA_DIR}"
  RATSLAM_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
ratslam_warnings(ratslam_test_util)

# A test binary with ratslam_test_util; each adds the libraries of what it tests.
function(ratslam_test name)
  add_executable(${name} ${ARGN})
  target_link_libraries(${name} PRIVATE ratslam_test_util GTest::gtest_main)
  ratslam_warnings(${name})
  gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60)
endfunction()

# The core alone: no eval, no OpenCV, no storage.
ratslam_test(core_tests
  test_util_test.cc
  common/check_test.cc
  common/field_error_test.cc
  common/file_util_test.cc
  core/adaptive_thresholds_test.cc
  core/angles_test.cc
  core/chain_reduced_laplacian_test.cc
  core/config_files_test.cc
  core/engine_test.cc
  core/experience_cursor_test.cc
  core/experience_map_test.cc
  core/local_view_reference.cc
  core/local_view_test.cc
  core/options_test.cc
  core/place_index_test.cc
  core/pose_cells_reference.cc
  core/pose_cells_test.cc
  core/view_preprocessor_test.cc
  core/visual_odometry_test.cc
)
target_link_libraries(core_tests PRIVATE hwy::hwy Eigen3::Eigen)

# Everything else needs every part of the project.
if(NOT RATSLAM_BUILD_EVERYTHING)
  message(STATUS "Tests: the engine's only (core_tests); the rest need RATSLAM_BUILD_SERVER, _CLIENT and _TOOLS")
  return()
endif()

# Pictures read from files (OpenCV), for the tests on real images.
add_library(ratslam_test_images STATIC test_images.cc)
target_link_libraries(ratslam_test_images PUBLIC ratslam_test_util PRIVATE opencv_core opencv_imgcodecs)
ratslam_warnings(ratslam_test_images)

# The core on real pictures from the shared data, which need OpenCV to decode: a binary of
# their own, so that core_tests needs neither OpenCV nor eval.
ratslam_test(core_image_tests
  core/local_view_reference.cc
  core/real_images_test.cc
)
target_link_libraries(core_image_tests PRIVATE ratslam_test_images)

add_library(ratslam_store_test_util STATIC postgres_server.cc storage/store_test_util.cc)
target_link_libraries(ratslam_store_test_util PUBLIC ratslam_test_util ratslam_storage ratslam_sim SQLite::SQLite3)
ratslam_warnings(ratslam_store_test_util)

ratslam_test(storage_tests
  storage/crash_test.cc
  storage/live_map_test.cc
  storage/map_store_contract_test.cc
  storage/power_cut_test.cc
  storage/resume_test.cc
  storage/sql_driver_test.cc
  storage/sqlite_map_store_test.cc
)
target_link_libraries(storage_tests PRIVATE ratslam_store_test_util)
if(RATSLAM_WITH_POSTGRESQL)
  target_sources(storage_tests PRIVATE storage/postgres_map_store_test.cc)
  target_compile_definitions(storage_tests PRIVATE RATSLAM_HAVE_POSTGRESQL=1)
endif()
target_compile_definitions(storage_tests PRIVATE RATSLAM_MAP_BINARY="$<TARGET_FILE:ratslam-map>")
add_dependencies(storage_tests ratslam-map)

# The part of gRPC's reflection protocol the server tests speak.
add_subdirectory(proto)

ratslam_test(server_tests
  server/api_compat_test.cc
  server/bad_request_test.cc
  server/call_parts_test.cc
  server/crash_consistency_test.cc
  server/executor_test.cc
  server/frames_test.cc
  server/hostile_client_test.cc
  server/map_graph_test.cc
  server/map_watch_test.cc
  server/map_worker_test.cc
  server/peer_auth_test.cc
  server/registry_test.cc
  server/server_test.cc
  server/watch_hub_test.cc
)
target_link_libraries(server_tests PRIVATE ratslam_store_test_util ratslam_server ratslam_client OpenSSL::SSL)
# Several servers on one PostgreSQL database (pg::Connection), and the HTTP side (Beast).
if(RATSLAM_WITH_POSTGRESQL)
  target_sources(server_tests PRIVATE server/cluster_test.cc server/failover_test.cc)
endif()
if(RATSLAM_WITH_HTTP)
  target_sources(server_tests PRIVATE server/http_gateway_test.cc server/metrics_test.cc)
  target_link_libraries(server_tests PRIVATE Boost::headers)
endif()
# The crash harness runs the real server program.
target_compile_definitions(server_tests PRIVATE RATSLAM_SERVER_BINARY="$<TARGET_FILE:ratslam-server>")
add_dependencies(server_tests ratslam-server)

# A program's test by its exit status (0, or fail for any non-zero one) and its output
# (an extended regex): CTest's PASS_REGULAR_EXPRESSION alone would ignore the status.
# (A semicolon in the command would split it into two arguments: CMake lists.)
function(ratslam_output_test name status regex)
  add_test(NAME ${name} COMMAND sh ${PROJECT_SOURCE_DIR}/tests/expect_output.sh ${status} ${regex} ${ARGN})
endfunction()
# Every program's --help says how to use it and exits 0 (without starting anything), and
# its --version names it and this build's version (help2man's manual pages read both).
foreach(program ratslam-server ratslam-client ratslam-map ratslam-eval ratslam-sim ratslam-load)
  ratslam_output_test(Programs.HelpOf${program} 0 "Usage:.*(OPTIONS|SUBCOMMAND|Options)" $<TARGET_FILE:${program}> --help)
  ratslam_output_test(Programs.VersionOf${program} 0 "^${program} ${PROJECT_VERSION}" $<TARGET_FILE:${program}> --version)
endforeach()
# The harness itself: a program that prints what is expected and then fails, fails.
ratslam_output_test(ExpectOutput.FailsOnAnExitStatus 0 "looks fine" sh -c "echo looks fine && exit 3")
set_tests_properties(ExpectOutput.FailsOnAnExitStatus PROPERTIES WILL_FAIL TRUE)

# Lists a running server's services through gRPC reflection. A program of its own: gRPC's
# reflection library, which the server links, already holds these message types.
add_executable(reflection_probe server/reflection_probe.cc)
target_link_libraries(reflection_probe PRIVATE ratslam_test_reflection_proto)
ratslam_warnings(reflection_probe)

# ratslam-server, ratslam-client and reflection, as programs, end to end.
ratslam_output_test(RatslamServer.ProgramsEndToEnd 0 "ratslam-server works"
  sh ${CMAKE_CURRENT_SOURCE_DIR}/server/server_cli_test.sh $<TARGET_FILE:ratslam-server>
                 $<TARGET_FILE:ratslam-client> $<TARGET_FILE:ratslam-map> $<TARGET_FILE:reflection_probe>
                 $<TARGET_FILE:ratslam-sim>
                 ${PROJECT_SOURCE_DIR}/config/sim_loop.pbtxt ${CMAKE_CURRENT_BINARY_DIR}/server_cli)

# 16 streams on 4 maps against the server program (docs/reliability.md reports its figures).
ratslam_output_test(RatslamServer.LoadTest16StreamsOn4Maps 0 "load held"
  sh ${CMAKE_CURRENT_SOURCE_DIR}/server/load_test.sh $<TARGET_FILE:ratslam-server>
                 $<TARGET_FILE:ratslam-load> $<TARGET_FILE:ratslam-map> ${PROJECT_SOURCE_DIR}/config/sim_loop.pbtxt
                 ${CMAKE_CURRENT_BINARY_DIR}/load_test)
set_tests_properties(RatslamServer.LoadTest16StreamsOn4Maps PROPERTIES RUN_SERIAL TRUE)

# `scripts/demo.sh --replicas 2`: two servers on a PostgreSQL of its own, the demo streamed
# through the one that does not write the map.
file(GLOB RATSLAM_INITDB /usr/lib/postgresql/*/bin/initdb)
if(RATSLAM_INITDB AND RATSLAM_WITH_POSTGRESQL)
  ratslam_output_test(Demo.TwoServersOnPostgresql 0 "which forwarded it to server 1, the map's writer"
    env RATSLAM_BUILD_DIR=${CMAKE_BINARY_DIR} bash ${PROJECT_SOURCE_DIR}/scripts/demo-replicas.sh 2 --laps 1)
  set_tests_properties(Demo.TwoServersOnPostgresql PROPERTIES TIMEOUT 300)
elseif(RATSLAM_WITH_POSTGRESQL)
  message(STATUS "PostgreSQL missing (scripts/debian-packages-postgres.txt): the two-server demo's test is not built")
endif()

# The web viewer in Debian's headless Chromium, through chromedriver (CI installs both).
find_program(CHROMIUM chromium)
find_program(CHROMEDRIVER chromedriver)
if(CHROMIUM AND CHROMEDRIVER AND RATSLAM_WITH_HTTP)
  ratslam_output_test(Viewer.InHeadlessChromium 0 "viewer works"
    python3 ${CMAKE_CURRENT_SOURCE_DIR}/viewer/viewer_test.py $<TARGET_FILE:ratslam-server> $<TARGET_FILE:ratslam-client>
            ${PROJECT_SOURCE_DIR}/config/sim_loop.pbtxt ${CMAKE_CURRENT_BINARY_DIR}/viewer)
  set_tests_properties(Viewer.InHeadlessChromium PROPERTIES TIMEOUT 300)
else()
  message(STATUS "chromium or chromedriver missing: the viewer's browser test is not built")
endif()

# The Python client package (client/python), installed into a venv and tested with pytest
# against the server program (CI installs scripts/debian-packages-python.txt).
execute_process(COMMAND /usr/bin/python3 -c "import grpc, google.protobuf, pytest, venv, ensurepip, setuptools, wheel"
                RESULT_VARIABLE RATSLAM_PYTHON_CLIENT_DEPS_MISSING OUTPUT_QUIET ERROR_QUIET)
find_program(GRPC_PYTHON_PLUGIN grpc_python_plugin)
if(RATSLAM_PYTHON_CLIENT_DEPS_MISSING EQUAL 0 AND GRPC_PYTHON_PLUGIN AND TARGET ratslam-sim)
  ratslam_output_test(Python.ClientPackage 0 " passed"
    sh ${PROJECT_SOURCE_DIR}/client/python/tests/run.sh ${CMAKE_BINARY_DIR})
  set_tests_properties(Python.ClientPackage PROPERTIES TIMEOUT 300)
else()
  message(STATUS "python3-grpcio, python3-protobuf, python3-pytest or python3-venv missing: the Python client "
                 "is not tested (scripts/debian-packages-python.txt)")
endif()

ratslam_test(eval_tests
  eval/adaptive_end_to_end_test.cc
  eval/ate_test.cc
  eval/clusters_test.cc
  eval/config_files_test.cc
  eval/dataset_test.cc
  eval/engine_sim_test.cc
  eval/offline_run_test.cc
  eval/place_recognition_test.cc
  eval/rosbag_test.cc
  eval/sim_test.cc
  eval/sweep_test.cc
  eval/trajectory_io_test.cc
)
target_link_libraries(eval_tests PRIVATE ratslam_eval ratslam_sim ratslam_dataset_args ratslam_test_images nlohmann_json::nlohmann_json
  SQLite::SQLite3)
# Bags are written with Debian's python3-rosbag, which only Debian's own python3 has (a
# python3 earlier on PATH, such as pyenv's, would not).
if(RATSLAM_HAVE_ROS1)
  find_program(RATSLAM_ROS_PYTHON python3 PATHS /usr/bin NO_DEFAULT_PATH REQUIRED)
  target_compile_definitions(eval_tests PRIVATE RATSLAM_HAVE_ROS1=1 RATSLAM_ROS_PYTHON="${RATSLAM_ROS_PYTHON}")
  if(RATSLAM_HAVE_ROS2_BAG)
    target_compile_definitions(eval_tests PRIVATE RATSLAM_HAVE_ROS2_BAG=1)
  endif()
  # The ROS 1 bridge against a real roscore, rosbag play and record, and a real server.
  find_program(RATSLAM_ROSCORE roscore)
  if(RATSLAM_HAVE_ROS1_NODE AND RATSLAM_ROSCORE)
    ratslam_output_test(RosBridge.StreamsABagAndResumesAcrossAServerKill 0 "ros bridge works"
      sh ${CMAKE_CURRENT_SOURCE_DIR}/ros_bridge/bridge_test.sh $<TARGET_FILE:ratslam-ros-bridge>
                     $<TARGET_FILE:ratslam-server> $<TARGET_FILE:ratslam-client> $<TARGET_FILE:ratslam-sim>
                     ${RATSLAM_ROS_PYTHON} ${PROJECT_SOURCE_DIR} ${CMAKE_CURRENT_BINARY_DIR}/ros_bridge)
    # Timed against a bag played at 2x: alone, as the load test is.
    set_tests_properties(RosBridge.StreamsABagAndResumesAcrossAServerKill PROPERTIES RUN_SERIAL TRUE TIMEOUT 300)
  elseif(CMAKE_SYSTEM_NAME STREQUAL "Linux")
    message(STATUS "ROS 1 node or roscore missing (scripts/debian-packages-ros.txt): the bridge's test is not built")
  endif()
  if(RATSLAM_HAVE_ROS1_NODE)
    ratslam_output_test(Programs.HelpOfRatslamRosBridge 0 "Usage: ratslam-ros-bridge.*_map"
      $<TARGET_FILE:ratslam-ros-bridge> --help)
    ratslam_output_test(Programs.VersionOfRatslamRosBridge 0 "^ratslam-ros-bridge ${PROJECT_VERSION}"
      $<TARGET_FILE:ratslam-ros-bridge> --version)
  endif()
  ratslam_output_test(Rosbag.ProgramsReadABag 0 "rosbag programs work"
    sh ${CMAKE_CURRENT_SOURCE_DIR}/eval/rosbag_cli_test.sh $<TARGET_FILE:ratslam-sim> $<TARGET_FILE:ratslam-eval>
                   $<TARGET_FILE:ratslam-server> $<TARGET_FILE:ratslam-client> ${RATSLAM_ROS_PYTHON} ${PROJECT_SOURCE_DIR}
                   ${CMAKE_CURRENT_BINARY_DIR}/rosbag_cli)
endif()

# The README's main command, end to end, and its error path.
ratslam_output_test(RatslamEval.RunsTheSimulatedDemo 0 "map statistics.*landmarks.*thresholds.*final map, as kept"
  $<TARGET_FILE:ratslam-eval> run --config ${PROJECT_SOURCE_DIR}/config/sim_loop.pbtxt --every 100)
file(WRITE ${CMAKE_CURRENT_BINARY_DIR}/bad_options.pbtxt "local_view { vt_shift_match: -3 }\n")
ratslam_output_test(RatslamEval.RejectsABadConfigNamingTheKey fail "bad_options.pbtxt:1: local_view.vt_shift_match must be in"
  $<TARGET_FILE:ratslam-eval> run --config ${CMAKE_CURRENT_BINARY_DIR}/bad_options.pbtxt)

# `ratslam-eval ate` on the shared trajectories (skipped where the datasets are absent).
set(trajectories ${RATSLAM_SHARED_DATA_DIR}/trajectories)
if(EXISTS ${trajectories}/KITTI_00_gt.txt)
  ratslam_output_test(RatslamEval.AteKittiSim3Json 0 "\"n\": 4541, \"rmse\": 0\\.9377090"
    $<TARGET_FILE:ratslam-eval> ate --gt ${trajectories}/KITTI_00_gt.txt --est ${trajectories}/KITTI_00_ORB.txt
    --align sim3 --json)
  ratslam_output_test(RatslamEval.AteTumTable 0 "pairs +2174 of 20956 ground-truth.*rmse +0\\.00811898"
    $<TARGET_FILE:ratslam-eval> ate --gt ${trajectories}/fr2_desk_groundtruth.txt
    --est ${trajectories}/fr2_desk_ORB.txt --max-dt 0.01)
endif()

# ratslam-sim on the real KITTI 00 route, read back by ratslam-eval.
if(EXISTS ${RATSLAM_SHARED_DATA_DIR}/kitti_poses/00.txt)
  ratslam_output_test(RatslamSim.KittiRouteRendersAndRuns 0 "folder dataset .*60 frames, its own odometry, with ground truth.*odometry alone"
    sh -c "$<TARGET_FILE:ratslam-sim> --route kitti:${RATSLAM_SHARED_DATA_DIR}/kitti_poses/00.txt --count 60 --quiet --out ${CMAKE_CURRENT_BINARY_DIR}/sim_kitti00 && $<TARGET_FILE:ratslam-eval> run --dataset ${CMAKE_CURRENT_BINARY_DIR}/sim_kitti00 --config ${PROJECT_SOURCE_DIR}/config/kitti_one_threshold.pbtxt --every 0 --quiet")
endif()

# The figures (matplotlib): a run with --out draws its trajectory and cluster histograms,
# and `plot picture` draws Fig. 2 from 3x1 views.
set(figures ${CMAKE_CURRENT_BINARY_DIR}/figures)
ratslam_output_test(RatslamEval.RunDrawsItsFigures 0 "figures drawn"
  sh -c "rm -rf ${figures} && $<TARGET_FILE:ratslam-eval> run --config ${PROJECT_SOURCE_DIR}/config/sim_loop.pbtxt --every 0 --quiet --out ${figures} && head -c 8 ${figures}/trajectory.png | od -c | grep -q 'P   N   G' && head -c 8 ${figures}/clusters.png | od -c | grep -q 'P   N   G' && echo figures drawn")
# `places --out` writes its curves and draws them: precision against recall per sequence length.
if(EXISTS ${RATSLAM_SHARED_DATA_DIR}/nordland/winter)
  set(places_report ${CMAKE_CURRENT_BINARY_DIR}/places_report)
  ratslam_output_test(RatslamEval.PlacesDrawsItsPrecisionRecall 0 "curves drawn"
    sh -c "rm -f ${places_report}.json ${places_report}.png && $<TARGET_FILE:ratslam-eval> places --config ${PROJECT_SOURCE_DIR}/config/nordland_two_threshold.pbtxt --dataset ${RATSLAM_SHARED_DATA_DIR}/nordland/summer --step 2 --count 120 --odometry groundtruth --queries ${RATSLAM_SHARED_DATA_DIR}/nordland/winter --lengths 1,10 --quiet --out ${places_report}.json && grep -q recall_at_99 ${places_report}.json && head -c 8 ${places_report}.png | od -c | grep -q 'P   N   G' && echo curves drawn")
endif()
# Nordland's truth is each frame's place along the route: a run says so, and gives no
# position error in metres.
if(EXISTS ${RATSLAM_SHARED_DATA_DIR}/nordland/summer)
  ratslam_output_test(RatslamEval.NordlandRunGivesNoPositionError 0
    "truth: each frame's place along the route.*position error  none: this dataset's truth is each frame's place"
    sh -c "$<TARGET_FILE:ratslam-eval> run --dataset ${RATSLAM_SHARED_DATA_DIR}/nordland/summer --config ${PROJECT_SOURCE_DIR}/config/nordland_two_threshold.pbtxt --count 40 --odometry groundtruth --quiet > ${CMAKE_CURRENT_BINARY_DIR}/nordland_run.txt && cat ${CMAKE_CURRENT_BINARY_DIR}/nordland_run.txt && ! grep -q 'position error against' ${CMAKE_CURRENT_BINARY_DIR}/nordland_run.txt")
endif()
# A stored map continued without --config runs on its own options: the camera's field of
# view is checked against the map's (82 degrees), not the default config's (50).
if(EXISTS ${RATSLAM_SHARED_DATA_DIR}/kitti_clips/sequences/06/calib.txt)
  set(fov_db ${CMAKE_CURRENT_BINARY_DIR}/fov_maps.db)
  ratslam_output_test(RatslamEval.AContinuedMapIsCheckedAgainstItsOwnOptions 0 "continued, no note"
    sh -c "rm -f ${fov_db}* && $<TARGET_FILE:ratslam-eval> run --dataset ${RATSLAM_SHARED_DATA_DIR}/kitti_clips/sequences/06 --config ${PROJECT_SOURCE_DIR}/config/kitti_two_threshold.pbtxt --db ${fov_db} --map campus --count 20 --quiet > /dev/null 2>&1 && $<TARGET_FILE:ratslam-eval> run --dataset ${RATSLAM_SHARED_DATA_DIR}/kitti_clips/sequences/06 --db ${fov_db} --map campus --first 20 --count 20 --quiet > ${fov_db}.out 2>&1 && ! grep 'field of view' ${fov_db}.out && echo continued, no note")
endif()
# `plot trajectory` on a multi-seed run's folder draws each seed-N/ run; on a folder no run
# wrote, it names the file it looked for.
set(seeds_run ${CMAKE_CURRENT_BINARY_DIR}/seeds_run)
ratslam_output_test(RatslamEval.PlotsEachSeedOfAMultiSeedRun 0 "wrote [^ ]*seed-2/trajectory.png"
  sh -c "rm -rf ${seeds_run} && $<TARGET_FILE:ratslam-eval> run --config ${PROJECT_SOURCE_DIR}/config/sim_loop.pbtxt --odometry-seeds 1-2 --every 0 --quiet --out ${seeds_run} > /dev/null && rm -f ${seeds_run}/seed-*/trajectory.png && $<TARGET_FILE:ratslam-eval> plot trajectory ${seeds_run} && head -c 8 ${seeds_run}/seed-1/trajectory.png | od -c | grep -q 'P   N   G'")
ratslam_output_test(RatslamEval.PlotNamesTheFileItLookedFor fail "empty_run/aligned.csv is missing"
  sh -c "mkdir -p ${CMAKE_CURRENT_BINARY_DIR}/empty_run && $<TARGET_FILE:ratslam-eval> plot trajectory ${CMAKE_CURRENT_BINARY_DIR}/empty_run")
file(WRITE ${CMAKE_CURRENT_BINARY_DIR}/picture_options.pbtxt
     "local_view { template_x_size: 3 template_y_size: 1 vt_shift_match: 0 vt_normalisation: 0.4 vt_create_threshold: 0.09 vt_recognize_threshold: 0.04 }\n")
ratslam_output_test(RatslamEval.DrawsTheClusterPicture 0 "picture drawn"
  sh -c "$<TARGET_FILE:ratslam-eval> clusters --config ${CMAKE_CURRENT_BINARY_DIR}/picture_options.pbtxt --quiet --points ${CMAKE_CURRENT_BINARY_DIR}/points.csv && $<TARGET_FILE:ratslam-eval> plot picture ${CMAKE_CURRENT_BINARY_DIR}/points.csv --out ${CMAKE_CURRENT_BINARY_DIR}/picture.png && head -c 8 ${CMAKE_CURRENT_BINARY_DIR}/picture.png | od -c | grep -q 'P   N   G' && echo picture drawn")
ratslam_output_test(RatslamEval.ThresholdOverridesAreValidated fail "with the options given on the command line: local_view.vt_recognize_threshold \\(s_m = 0.03\\) must not exceed"
  $<TARGET_FILE:ratslam-eval> run --config ${PROJECT_SOURCE_DIR}/config/sim_loop.pbtxt --s-c 0.02 --every 0)

# ratslam-eval run --db and every ratslam-map subcommand on a real database file.
ratslam_output_test(RatslamMap.CommandLineEndToEnd 0 "ratslam-map works"
  sh ${CMAKE_CURRENT_SOURCE_DIR}/storage/ratslam_map_cli_test.sh $<TARGET_FILE:ratslam-eval>
                 $<TARGET_FILE:ratslam-map> ${PROJECT_SOURCE_DIR}/config/sim_loop.pbtxt
                 ${CMAKE_CURRENT_BINARY_DIR}/ratslam_map_cli)

# The Docker files, read; scripts/docker-test.sh builds and runs the image (podman).
ratslam_output_test(Docker.FilesAgreeWithCiWhenRead 0 "docker files agree"
  sh ${CMAKE_CURRENT_SOURCE_DIR}/docker_packages_test.sh ${PROJECT_SOURCE_DIR})
# The Docker image's runtime stage installs only what the programs load: checked on the
# programs as the image builds them, not a sanitizer's (which load more, zlib among them).
if(NOT RATSLAM_SANITIZE)
  ratslam_output_test(Docker.RuntimePackagesAreWhatTheProgramsLoad 0 "runtime packages are what the programs load"
    sh ${CMAKE_CURRENT_SOURCE_DIR}/runtime_packages_test.sh ${PROJECT_SOURCE_DIR}/scripts/debian-packages-runtime.txt
                   --optional ${PROJECT_SOURCE_DIR}/scripts/debian-packages-runtime-ros.txt $<TARGET_FILE:ratslam-server> $<TARGET_FILE:ratslam-client> $<TARGET_FILE:ratslam-map>)
endif()

# A program outside this tree, built against an installed copy of this build
# (find_package(ratslam), ratslam::client and ratslam::core), streams frames to the
# installed ratslam-server; every installed header compiles on its own. Not under the
# sanitizers, whose libraries an outside program would not link.
if(NOT RATSLAM_SANITIZE AND NOT RATSLAM_FUZZ)
  ratslam_output_test(Install.AnOutsideProgramStreamsToTheInstalledServer 0 "installed package works"
    sh ${CMAKE_CURRENT_SOURCE_DIR}/install/consumer_test.sh ${CMAKE_BINARY_DIR} ${CMAKE_CURRENT_SOURCE_DIR}/install/consumer
                   ${CMAKE_CURRENT_BINARY_DIR}/install_test ${CMAKE_GENERATOR} ${CMAKE_CXX_COMPILER})
  set_tests_properties(Install.AnOutsideProgramStreamsToTheInstalledServer PROPERTIES TIMEOUT 900)
  # The same from the Debian packages (cpack), with what a package must hold.
  ratslam_output_test(Install.DebianPackagesHoldWhatTheyShould 0 "the Debian packages hold what they should"
    sh ${CMAKE_CURRENT_SOURCE_DIR}/packages/debs_test.sh ${CMAKE_BINARY_DIR} ${PROJECT_SOURCE_DIR}/scripts/debian-packages-runtime.txt
                   ${PROJECT_SOURCE_DIR}/scripts/debian-packages-runtime-ros.txt
                   ${CMAKE_CURRENT_SOURCE_DIR}/install/consumer ${CMAKE_CURRENT_BINARY_DIR}/debs_test ${CMAKE_GENERATOR}
                   ${CMAKE_CXX_COMPILER})
  set_tests_properties(Install.DebianPackagesHoldWhatTheyShould PROPERTIES TIMEOUT 900)
endif()
