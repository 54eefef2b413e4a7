# ratslam_server: the gRPC services and the ratslam-server program.
add_library(ratslam_server
  auth.cc
  config.cc
  executor.cc
  frames.cc
  handlers/graph.cc
  handlers/localize.cc
  handlers/maps.cc
  handlers/stream.cc
  handlers/transfers.cc
  handlers/watch.cc
  map_content.cc
  map_worker.cc
  registry.cc
  scratch_dir.cc
  server.cc
  service.cc
  service_context.cc
  watch_hub.cc
  status.cc
)
target_link_libraries(ratslam_server
  PUBLIC ratslam_storage ratslam_file_digest ratslam_grpc_proto ratslam_frame_memory gRPC::grpc++ gRPC::grpc++_reflection opencv_core opencv_imgcodecs JPEG::JPEG
         spdlog::spdlog)
ratslam_warnings(ratslam_server)

add_executable(ratslam-server ratslam_server_main.cc)
target_link_libraries(ratslam-server PRIVATE ratslam_server CLI11::CLI11)
ratslam_warnings(ratslam-server)
