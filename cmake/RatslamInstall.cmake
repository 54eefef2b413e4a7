# `cmake --install`: the libraries a program outside this tree builds against (ratslam::core,
# ratslam::client and what they link), their public headers under include/ratslam/, the
# programs, the protos, the configs and the plotting script, and a CMake package:
#
#   find_package(ratslam 0.1 REQUIRED COMPONENTS client)
#   target_link_libraries(robot PRIVATE ratslam::client ratslam::core)
#
# tests/install/ builds such a program against an installed copy (CTest
# Install.AnOutsideProgramStreamsToTheInstalledServer).
include(CMakePackageConfigHelpers)
set(RATSLAM_INSTALL_CMAKEDIR ${CMAKE_INSTALL_LIBDIR}/cmake/ratslam)

set(ratslam_libraries ratslam_common ratslam_field_error ratslam_proto ratslam_core)
set(ratslam_components core)
if(RATSLAM_BUILD_CLIENT)
  list(APPEND ratslam_libraries ratslam_grpc_proto ratslam_file_digest ratslam_client)
  list(APPEND ratslam_components client)
endif()
install(TARGETS ${ratslam_libraries} EXPORT ratslamTargets
  ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR} COMPONENT development
  LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR} COMPONENT development
  FILE_SET HEADERS DESTINATION ${RATSLAM_INSTALL_INCLUDEDIR} COMPONENT development)
# The generated message and service headers (the protos' own folders under include/ratslam/).
install(DIRECTORY ${PROJECT_BINARY_DIR}/proto/ DESTINATION ${RATSLAM_INSTALL_INCLUDEDIR} COMPONENT development
  FILES_MATCHING PATTERN "*.pb.h" PATTERN "CMakeFiles" EXCLUDE)
# The API itself, for clients in other languages.
install(DIRECTORY ${PROJECT_SOURCE_DIR}/proto/ DESTINATION ${CMAKE_INSTALL_DATADIR}/ratslam/proto COMPONENT development
  FILES_MATCHING PATTERN "*.proto")

set(ratslam_programs)
foreach(program ratslam-server ratslam-map ratslam-client ratslam-load ratslam-eval ratslam-sim ratslam-ros-bridge)
  if(TARGET ${program})
    list(APPEND ratslam_programs ${program})
  endif()
endforeach()
if(ratslam_programs)
  install(TARGETS ${ratslam_programs} EXPORT ratslamTargets RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR}
          COMPONENT programs)
  install(DIRECTORY ${PROJECT_SOURCE_DIR}/config/ DESTINATION ${CMAKE_INSTALL_DATADIR}/ratslam/config
          COMPONENT programs FILES_MATCHING PATTERN "*.pbtxt" PATTERN "*.ini")
endif()
if(RATSLAM_BUILD_TOOLS)
  install(FILES ${PROJECT_SOURCE_DIR}/eval/plots/ratslam_plots.py DESTINATION ${CMAKE_INSTALL_DATADIR}/ratslam
          COMPONENT programs)
endif()

install(EXPORT ratslamTargets NAMESPACE ratslam:: DESTINATION ${RATSLAM_INSTALL_CMAKEDIR} COMPONENT development)
configure_package_config_file(${PROJECT_SOURCE_DIR}/cmake/ratslamConfig.cmake.in
  ${PROJECT_BINARY_DIR}/ratslamConfig.cmake INSTALL_DESTINATION ${RATSLAM_INSTALL_CMAKEDIR})
# 0.x: a minor version may change the API.
write_basic_package_version_file(${PROJECT_BINARY_DIR}/ratslamConfigVersion.cmake COMPATIBILITY SameMinorVersion)
install(FILES ${PROJECT_BINARY_DIR}/ratslamConfig.cmake ${PROJECT_BINARY_DIR}/ratslamConfigVersion.cmake
        DESTINATION ${RATSLAM_INSTALL_CMAKEDIR} COMPONENT development)
