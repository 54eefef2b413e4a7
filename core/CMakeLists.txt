# ratslam_core (ratslam::core once installed): the RatSLAM engine. No gRPC, no SQLite, no
# file formats: a robot can link it on its own (Protobuf, Abseil, Highway and the
# header-only Eigen are its only dependencies; -DRATSLAM_BUILD_SERVER=OFF
# -DRATSLAM_BUILD_CLIENT=OFF -DRATSLAM_BUILD_TOOLS=OFF builds nothing else).
add_library(ratslam_core
  adaptive_thresholds.cc
  agent.cc
  chain_reduced_laplacian.cc
  engine.cc
  experience_cursor.cc
  experience_map.cc
  local_view.cc
  map.cc
  options.cc
  place_index.cc
  place_sequence.cc
  pose_cells.cc
  sad_scan.cc
  scan_pool.cc
  view_preprocessor.cc
  visual_odometry.cc
)
add_library(ratslam::core ALIAS ratslam_core)
# The public headers are installed; the internal ones are what the .cc files share.
target_sources(ratslam_core
  PUBLIC FILE_SET HEADERS BASE_DIRS ${PROJECT_SOURCE_DIR} FILES
    adaptive_thresholds.h
    agent.h
    engine.h
    experience_cursor.h
    experience_map.h
    local_view.h
    map.h
    options.h
    place_index.h
    place_sequence.h
    pose_cells.h
    sad_scan.h
    scan_pool.h
    types.h
    view_preprocessor.h
    visual_odometry.h
  PRIVATE FILE_SET internal_headers TYPE HEADERS BASE_DIRS ${PROJECT_SOURCE_DIR} FILES
    angles.h
    chain_reduced_laplacian.h
)
set_target_properties(ratslam_core PROPERTIES EXPORT_NAME core)
target_link_libraries(ratslam_core
  PUBLIC ratslam_common ratslam_field_error ratslam_proto absl::flat_hash_map absl::status absl::statusor absl::strings
  PRIVATE hwy::hwy Eigen3::Eigen)
ratslam_warnings(ratslam_core)
