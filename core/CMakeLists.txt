# ratslam_core: the RatSLAM engine. No gRPC, no SQLite, no file formats: a robot can link
# it on its own (protobuf, Abseil, Highway and the header-only Eigen are its only
# dependencies).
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
target_include_directories(ratslam_core PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(ratslam_core
  PUBLIC ratslam_common ratslam_field_error ratslam_proto absl::status absl::statusor absl::strings
  PRIVATE hwy::hwy Eigen3::Eigen)
ratslam_warnings(ratslam_core)
