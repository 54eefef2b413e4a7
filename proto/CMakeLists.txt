# ratslam_proto: the protobuf messages every other target speaks.
add_library(ratslam_proto
  ratslam/v1/options.proto
  ratslam/v1/state.proto
  ratslam/v1/store.proto
)
protobuf_generate(TARGET ratslam_proto
  IMPORT_DIRS ${CMAKE_CURRENT_SOURCE_DIR}
  PROTOC_OUT_DIR ${CMAKE_CURRENT_BINARY_DIR})
target_include_directories(ratslam_proto SYSTEM PUBLIC ${CMAKE_CURRENT_BINARY_DIR})
target_link_libraries(ratslam_proto PUBLIC protobuf::libprotobuf)
