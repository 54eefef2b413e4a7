# ratslam_test_reflection_proto: the part of gRPC's reflection protocol the tests speak.
add_library(ratslam_test_reflection_proto grpc/reflection/v1alpha/reflection.proto)
protobuf_generate(TARGET ratslam_test_reflection_proto
  IMPORT_DIRS ${CMAKE_CURRENT_SOURCE_DIR}
  PROTOC_OUT_DIR ${CMAKE_CURRENT_BINARY_DIR})
protobuf_generate(TARGET ratslam_test_reflection_proto
  LANGUAGE grpc
  GENERATE_EXTENSIONS .grpc.pb.h .grpc.pb.cc
  PLUGIN "protoc-gen-grpc=$<TARGET_FILE:gRPC::grpc_cpp_plugin>"
  IMPORT_DIRS ${CMAKE_CURRENT_SOURCE_DIR}
  PROTOC_OUT_DIR ${CMAKE_CURRENT_BINARY_DIR})
target_include_directories(ratslam_test_reflection_proto SYSTEM PUBLIC ${CMAKE_CURRENT_BINARY_DIR})
target_link_libraries(ratslam_test_reflection_proto PUBLIC gRPC::grpc++)
