# Small pieces every component uses: the status macros (header only), reading a file, and
# the allocator policy for frame buffers (its own library: the server and the client
# programs link it, the libraries do not).
add_library(ratslam_common file_util.cc)
add_library(ratslam::common ALIAS ratslam_common)
target_sources(ratslam_common PUBLIC FILE_SET HEADERS BASE_DIRS ${PROJECT_SOURCE_DIR}
  FILES check.h file_util.h mutex.h status_macros.h)
target_link_libraries(ratslam_common PUBLIC absl::status absl::statusor absl::strings absl::time absl::base)
set_target_properties(ratslam_common PROPERTIES EXPORT_NAME common)
ratslam_warnings(ratslam_common)

add_library(ratslam_frame_memory frame_memory.cc)
target_include_directories(ratslam_frame_memory PUBLIC ${PROJECT_SOURCE_DIR})
ratslam_warnings(ratslam_frame_memory)

# Errors that name the request field at fault (google.rpc.BadRequest); its own library
# because it speaks protobuf, which the pieces above do not.
add_library(ratslam_field_error field_error.cc)
add_library(ratslam::field_error ALIAS ratslam_field_error)
target_sources(ratslam_field_error PUBLIC FILE_SET HEADERS BASE_DIRS ${PROJECT_SOURCE_DIR} FILES field_error.h)
target_link_libraries(ratslam_field_error PUBLIC absl::status absl::strings ratslam_proto)
set_target_properties(ratslam_field_error PROPERTIES EXPORT_NAME field_error)
ratslam_warnings(ratslam_field_error)

# The SHA-256 of a map file as it travels (OpenSSL): the server and the client library.
if(RATSLAM_BUILD_SERVER OR RATSLAM_BUILD_CLIENT)
  add_library(ratslam_file_digest file_digest.cc)
  add_library(ratslam::file_digest ALIAS ratslam_file_digest)
  target_sources(ratslam_file_digest PUBLIC FILE_SET HEADERS BASE_DIRS ${PROJECT_SOURCE_DIR} FILES file_digest.h)
  target_link_libraries(ratslam_file_digest PUBLIC absl::strings PRIVATE OpenSSL::Crypto)
  set_target_properties(ratslam_file_digest PROPERTIES EXPORT_NAME file_digest)
  ratslam_warnings(ratslam_file_digest)
endif()
