# The viewer's files, compiled in (CMake runs again when one changes).
if(RATSLAM_WITH_HTTP)
  set(viewer_files viewer/index.html viewer/viewer.js viewer/viewer.css viewer/favicon.svg)
  set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS ${viewer_files})
  file(READ viewer/index.html VIEWER_HTML)
  file(READ viewer/viewer.js VIEWER_JS)
  file(READ viewer/viewer.css VIEWER_CSS)
  file(READ viewer/favicon.svg VIEWER_ICON)
  configure_file(viewer_assets.cc.in ${CMAKE_CURRENT_BINARY_DIR}/viewer_assets.cc @ONLY)
endif()

# ratslam_server: the gRPC services and the ratslam-server program.
add_library(ratslam_server
  auth.cc
  call_limits.cc
  config.cc
  executor.cc
  forwarded_session.cc
  forwarded_watch.cc
  forwarder.cc
  frames.cc
  handlers/graph.cc
  handlers/localize.cc
  handlers/maps.cc
  handlers/stream.cc
  handlers/transfers.cc
  handlers/watch.cc
  map_content.cc
  map_worker.cc
  metrics.cc
  peer_auth.cc
  registry.cc
  scratch_dir.cc
  server.cc
  service.cc
  service_context.cc
  stream_set.cc
  transfer_set.cc
  watch_hub.cc
  status.cc
)
target_link_libraries(ratslam_server
  PUBLIC ratslam_storage ratslam_file_digest ratslam_grpc_proto ratslam_frame_memory gRPC::grpc++ gRPC::grpc++_reflection opencv_core opencv_imgcodecs JPEG::JPEG
         spdlog::spdlog
  PRIVATE OpenSSL::SSL OpenSSL::Crypto absl::random_random)
# The HTTP side (viewer, JSON API), or the stand-in that refuses http_listen
# (-DRATSLAM_WITH_HTTP=OFF).
if(RATSLAM_WITH_HTTP)
  target_sources(ratslam_server PRIVATE http_gateway.cc ${CMAKE_CURRENT_BINARY_DIR}/viewer_assets.cc)
  target_link_libraries(ratslam_server PRIVATE Boost::headers)
else()
  target_sources(ratslam_server PRIVATE http_gateway_missing.cc)
endif()
ratslam_warnings(ratslam_server)

add_executable(ratslam-server ratslam_server_main.cc)
target_link_libraries(ratslam-server PRIVATE ratslam_server CLI11::CLI11)
ratslam_warnings(ratslam-server)
