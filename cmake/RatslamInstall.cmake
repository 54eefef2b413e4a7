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

# The programs, in three components, each a Debian package of its own (cmake/RatslamPackage.cmake):
# `server` (ratslam-server), `programs` (the tools) and `ros_bridge` (which needs ROS 1). Each
# has its own export set, included by ratslamConfig.cmake where it is installed, so that the
# development package does not name programs that are not there.
set(ratslam_program_components
  server ratslam-server
  programs "ratslam-map ratslam-client ratslam-load ratslam-eval ratslam-sim"
  ros_bridge ratslam-ros-bridge)
# Each program's manual page, made from its --help by help2man (scripts/debian-packages.txt):
# `man ratslam-server` where it is installed. Not in sanitizer or fuzzing builds, which
# install nothing.
set(ratslam_man_names
  ratslam-server "RatSLAM map server: stream frames, get poses, keep maps"
  ratslam-map "inspect and maintain RatSLAM map databases"
  ratslam-client "client of the RatSLAM map server"
  ratslam-load "concurrent streams against a RatSLAM map server"
  ratslam-eval "run the RatSLAM engine offline and evaluate what it builds"
  ratslam-sim "render a route through a procedural town into an image-folder dataset"
  ratslam-ros-bridge "ROS 1 node that streams a robot to a RatSLAM map server")
find_program(RATSLAM_HELP2MAN help2man)
set(ratslam_man_pages)
function(ratslam_man_page program component)
  if(NOT RATSLAM_HELP2MAN OR RATSLAM_SANITIZE OR RATSLAM_FUZZ)
    return()
  endif()
  list(FIND ratslam_man_names ${program} at)
  math(EXPR at "${at} + 1")
  list(GET ratslam_man_names ${at} name)
  set(page ${PROJECT_BINARY_DIR}/man/${program}.1.gz)
  add_custom_command(OUTPUT ${page}
    COMMAND ${CMAKE_COMMAND} -E make_directory ${PROJECT_BINARY_DIR}/man
    COMMAND sh -c "\"$0\" --no-info --no-discard-stderr --version-string=\"$1\" --name=\"$2\" \"$3\" | gzip -9n > \"$4\""
            ${RATSLAM_HELP2MAN} ${PROJECT_VERSION} ${name} $<TARGET_FILE:${program}> ${page}
    DEPENDS ${program} VERBATIM COMMENT "Manual page of ${program}")
  set(ratslam_man_pages ${ratslam_man_pages} ${page} PARENT_SCOPE)
  install(FILES ${page} DESTINATION ${CMAKE_INSTALL_MANDIR}/man1 COMPONENT ${component})
endfunction()
while(ratslam_program_components)
  list(POP_FRONT ratslam_program_components component programs)
  separate_arguments(programs)
  set(installed)
  foreach(program ${programs})
    if(TARGET ${program})
      list(APPEND installed ${program})
    endif()
  endforeach()
  if(installed)
    install(TARGETS ${installed} EXPORT ratslam_${component}_targets RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR}
            COMPONENT ${component})
    install(EXPORT ratslam_${component}_targets NAMESPACE ratslam:: DESTINATION ${RATSLAM_INSTALL_CMAKEDIR}
            FILE ratslam-${component}-targets.cmake COMPONENT ${component})
    foreach(program ${installed})
      # `PROGRAM --version` says this (and help2man puts it in the manual page).
      target_compile_definitions(${program} PRIVATE RATSLAM_VERSION="${PROJECT_VERSION}")
      ratslam_man_page(${program} ${component})
    endforeach()
  endif()
endwhile()
if(ratslam_man_pages)
  add_custom_target(ratslam_man_pages ALL DEPENDS ${ratslam_man_pages})
endif()
# The configs: the server's, every key documented, beside the server; the rest with the tools.
if(TARGET ratslam-server)
  install(FILES ${PROJECT_SOURCE_DIR}/config/server.pbtxt DESTINATION ${CMAKE_INSTALL_DATADIR}/ratslam/config
          COMPONENT server)
endif()
if(TARGET ratslam-map)
  install(DIRECTORY ${PROJECT_SOURCE_DIR}/config/ DESTINATION ${CMAKE_INSTALL_DATADIR}/ratslam/config
          COMPONENT programs FILES_MATCHING PATTERN "*.pbtxt" PATTERN "*.ini" PATTERN server.pbtxt EXCLUDE)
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
