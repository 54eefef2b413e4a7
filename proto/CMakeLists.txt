# ratslam_proto: the protobuf messages every other target speaks, and google.rpc's status
# and BadRequest detail, which errors that name a field carry.
add_library(ratslam_proto
  google/rpc/status.proto
  google/rpc/error_details.proto
  ratslam/v1/options.proto
  ratslam/v1/state.proto
  ratslam/v1/store.proto
  ratslam/v1/server.proto
)
protobuf_generate(TARGET ratslam_proto
  IMPORT_DIRS ${CMAKE_CURRENT_SOURCE_DIR}
  PROTOC_OUT_DIR ${CMAKE_CURRENT_BINARY_DIR})
target_include_directories(ratslam_proto SYSTEM PUBLIC $<BUILD_INTERFACE:${CMAKE_CURRENT_BINARY_DIR}>
                                                  $<INSTALL_INTERFACE:${RATSLAM_INSTALL_INCLUDEDIR}>)
target_link_libraries(ratslam_proto PUBLIC protobuf::libprotobuf)
set_target_properties(ratslam_proto PROPERTIES EXPORT_NAME proto)
add_library(ratslam::proto ALIAS ratslam_proto)

# The server's API needs gRPC: only for the server and the client library.
if(NOT (RATSLAM_BUILD_SERVER OR RATSLAM_BUILD_CLIENT))
  return()
endif()

# ratslam_grpc_proto: the server's API (messages and gRPC services), and the standard
# health-checking protocol for clients.
add_library(ratslam_grpc_proto
  ratslam/v1/slam.proto
  grpc/health/v1/health.proto
)
protobuf_generate(TARGET ratslam_grpc_proto
  IMPORT_DIRS ${CMAKE_CURRENT_SOURCE_DIR}
  PROTOC_OUT_DIR ${CMAKE_CURRENT_BINARY_DIR})
protobuf_generate(TARGET ratslam_grpc_proto
  LANGUAGE grpc
  GENERATE_EXTENSIONS .grpc.pb.h .grpc.pb.cc
  PLUGIN "protoc-gen-grpc=$<TARGET_FILE:gRPC::grpc_cpp_plugin>"
  IMPORT_DIRS ${CMAKE_CURRENT_SOURCE_DIR}
  PROTOC_OUT_DIR ${CMAKE_CURRENT_BINARY_DIR})
target_include_directories(ratslam_grpc_proto SYSTEM PUBLIC $<BUILD_INTERFACE:${CMAKE_CURRENT_BINARY_DIR}>
                                                       $<INSTALL_INTERFACE:${RATSLAM_INSTALL_INCLUDEDIR}>)
target_link_libraries(ratslam_grpc_proto PUBLIC ratslam_proto gRPC::grpc++)
set_target_properties(ratslam_grpc_proto PROPERTIES EXPORT_NAME grpc_proto)
add_library(ratslam::grpc_proto ALIAS ratslam_grpc_proto)
