# ratslam_client: the MapClient library a robot program links against, and ratslam-client.
add_library(ratslam_client map_client.cc)
target_include_directories(ratslam_client PUBLIC ${PROJECT_SOURCE_DIR})
target_link_libraries(ratslam_client PUBLIC ratslam_common ratslam_grpc_proto ratslam_file_digest gRPC::grpc++ absl::status absl::statusor)
ratslam_warnings(ratslam_client)

add_executable(ratslam-client ratslam_client_main.cc)
target_link_libraries(ratslam-client PRIVATE ratslam_client ratslam_dataset_args ratslam_frame_memory CLI11::CLI11)
ratslam_warnings(ratslam-client)

add_executable(ratslam-load ratslam_load_main.cc)
target_link_libraries(ratslam-load PRIVATE ratslam_client ratslam_eval ratslam_frame_memory CLI11::CLI11)
ratslam_warnings(ratslam-load)
