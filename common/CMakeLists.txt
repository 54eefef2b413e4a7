# Small pieces every component uses: the status macros (header only), reading a file, and
# the allocator policy for frame buffers (its own library: the server and the client
# programs link it, the libraries do not).
add_library(ratslam_common file_util.cc)
target_include_directories(ratslam_common PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(ratslam_common PUBLIC absl::status absl::statusor absl::strings absl::time)
ratslam_warnings(ratslam_common)

add_library(ratslam_frame_memory frame_memory.cc)
target_include_directories(ratslam_frame_memory PUBLIC ${PROJECT_SOURCE_DIR})
ratslam_warnings(ratslam_frame_memory)

# Errors that name the request field at fault (google.rpc.BadRequest); its own library
# because it speaks protobuf, which the pieces above do not.
add_library(ratslam_field_error field_error.cc)
target_include_directories(ratslam_field_error PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(ratslam_field_error PUBLIC absl::status absl::strings ratslam_proto)
ratslam_warnings(ratslam_field_error)
