# ratslam_client (ratslam::client once installed): the MapClient library a robot program
# links against; and, with the tools, ratslam-client and ratslam-load.
add_library(ratslam_client map_client.cc)
add_library(ratslam::client ALIAS ratslam_client)
target_sources(ratslam_client PUBLIC FILE_SET HEADERS BASE_DIRS ${PROJECT_SOURCE_DIR} FILES map_client.h)
target_link_libraries(ratslam_client PUBLIC ratslam_common ratslam_grpc_proto gRPC::grpc++ absl::status absl::statusor
  PRIVATE ratslam_file_digest)
set_target_properties(ratslam_client PROPERTIES EXPORT_NAME client)
ratslam_warnings(ratslam_client)

if(NOT RATSLAM_BUILD_TOOLS)
  return()  # the programs read datasets (dataset/)
endif()

add_executable(ratslam-client ratslam_client_main.cc)
target_link_libraries(ratslam-client PRIVATE ratslam_client ratslam_file_digest ratslam_dataset_args ratslam_ate
  ratslam_frame_memory CLI11::CLI11)
ratslam_warnings(ratslam-client)

add_executable(ratslam-load ratslam_load_main.cc)
target_link_libraries(ratslam-load PRIVATE ratslam_client ratslam_sim ratslam_frame_memory CLI11::CLI11)
ratslam_warnings(ratslam-load)
