# Debian packages, made with CPack from the install rules (cmake/RatslamInstall.cmake):
#
#   cmake --build build && (cd build && cpack)      # build/packages/*.deb
#
#   ratslam-server       the server, its systemd unit (packaging/ratslam-server.service), its
#                        config /etc/ratslam/server.pbtxt (a conffile) and the ratslam user
#   ratslam-tools        ratslam-client, -map, -load, -eval, -sim, the configs, the plotting script
#   ratslam-ros-bridge   the ROS 1 node, where it was built
#   libratslam-dev       ratslam::core and ratslam::client: static libraries, headers, protos and
#                        the CMake package
#
# The programs' dependencies are what dpkg-shlibdeps finds they load, with the versions
# this build needs: the packages scripts/debian-packages-runtime.txt lists (CTest
# Install.DebianPackagesHoldWhatTheyShould checks it, and lintian). libratslam-dev's are
# the -dev packages its CMake package finds, in the release series this build compiled
# against. scripts/deb-test.sh installs the packages into a clean Debian 12 and runs the
# service under systemd there.
set(CPACK_GENERATOR DEB)
set(CPACK_PACKAGE_NAME ratslam)
set(CPACK_PACKAGE_VENDOR "RatSLAM map server")
set(CPACK_PACKAGE_CONTACT "RatSLAM map server maintainers <maintainers@users.noreply.ratslammap.example>")
set(CPACK_PACKAGE_VERSION ${PROJECT_VERSION})
set(CPACK_PACKAGING_INSTALL_PREFIX /usr)
set(CPACK_PACKAGE_DIRECTORY ${PROJECT_BINARY_DIR}/packages)  # cpack -B DIR: DIR
set(CPACK_STRIP_FILES ON)
set(CPACK_DEB_COMPONENT_INSTALL ON)
set(CPACK_DEBIAN_FILE_NAME DEB-DEFAULT)
# The Debian revision: packaging/debian/changelog's first entry is ${PROJECT_VERSION}-1.
set(CPACK_DEBIAN_PACKAGE_RELEASE 1)
set(CPACK_DEBIAN_PACKAGE_SECTION science)
set(CPACK_DEBIAN_PACKAGE_SHLIBDEPS ON)
set(CPACK_DEBIAN_PACKAGE_CONTROL_STRICT_PERMISSION ON)

# Every package's /usr/share/doc/PACKAGE: the copyright file and the changelog, as Debian
# policy asks.
file(MAKE_DIRECTORY ${PROJECT_BINARY_DIR}/packaging)
set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS ${PROJECT_SOURCE_DIR}/packaging/debian/changelog)
# gzip -n: no name or time in the header, so that the same changelog makes the same file.
execute_process(COMMAND gzip -9nc ${PROJECT_SOURCE_DIR}/packaging/debian/changelog
                OUTPUT_FILE ${PROJECT_BINARY_DIR}/packaging/changelog.Debian.gz COMMAND_ERROR_IS_FATAL ANY)
function(ratslam_package_docs component package)
  install(FILES ${PROJECT_SOURCE_DIR}/packaging/debian/copyright ${PROJECT_BINARY_DIR}/packaging/changelog.Debian.gz
          DESTINATION ${CMAKE_INSTALL_DATAROOTDIR}/doc/${package} COMPONENT ${component} EXCLUDE_FROM_ALL)
endfunction()

# `PACKAGE (>= V), PACKAGE (<< NEXT)` for the -dev package installed here, V its upstream
# version and NEXT the next release series (1.51.1: 1.52; Abseil's 20220623.1: 20220624): the
# static libraries and the generated headers hold code of that series.
function(ratslam_dev_depend out package)
  execute_process(COMMAND dpkg-query -W -f=\${Version} ${package} OUTPUT_VARIABLE version
                  RESULT_VARIABLE failed ERROR_QUIET)
  if(failed OR version STREQUAL "")
    set(${out} ${package} PARENT_SCOPE)  # not a Debian machine: the bare name
    return()
  endif()
  string(REGEX REPLACE "-[^-]*$" "" upstream "${version}")
  if(upstream MATCHES "^([0-9]+:)?(0~)?([0-9][0-9][0-9][0-9][0-9][0-9][0-9][0-9])\\.")  # Abseil's YYYYMMDD.N
    math(EXPR next "${CMAKE_MATCH_3} + 1")
    set(next "${CMAKE_MATCH_1}${CMAKE_MATCH_2}${next}")
  elseif(upstream MATCHES "^([0-9]+:)?([0-9]+)\\.([0-9]+)")
    math(EXPR minor "${CMAKE_MATCH_3} + 1")
    set(next "${CMAKE_MATCH_1}${CMAKE_MATCH_2}.${minor}")
  else()
    set(${out} "${package} (>= ${upstream})" PARENT_SCOPE)
    return()
  endif()
  set(${out} "${package} (>= ${upstream}), ${package} (<< ${next})" PARENT_SCOPE)
endfunction()

set(CPACK_COMPONENTS_ALL development)
set(CPACK_DEBIAN_DEVELOPMENT_PACKAGE_NAME libratslam-dev)
set(CPACK_DEBIAN_DEVELOPMENT_PACKAGE_SECTION libdevel)
set(CPACK_COMPONENT_DEVELOPMENT_DESCRIPTION
    "RatSLAM engine and map server client, for C++ programs
The static libraries ratslam::core (the RatSLAM engine, with two-threshold
visual landmarks) and ratslam::client (the map server's gRPC client), their
headers, the protos and a CMake package:
find_package(ratslam COMPONENTS client).")
set(ratslam_dev_depends)
set(ratslam_dev_packages libabsl-dev libprotobuf-dev libhwy-dev libeigen3-dev)
if(RATSLAM_BUILD_CLIENT)
  list(APPEND ratslam_dev_packages libgrpc++-dev libssl-dev protobuf-compiler-grpc)
endif()
foreach(package ${ratslam_dev_packages})
  if(package MATCHES "^(libabsl-dev|libprotobuf-dev|libgrpc\\+\\+-dev|protobuf-compiler-grpc)$")
    ratslam_dev_depend(depend ${package})
  else()
    set(depend ${package})
  endif()
  list(APPEND ratslam_dev_depends "${depend}")
endforeach()
list(JOIN ratslam_dev_depends ", " CPACK_DEBIAN_DEVELOPMENT_PACKAGE_DEPENDS)
set(CPACK_DEBIAN_DEVELOPMENT_PACKAGE_SHLIBDEPS OFF)
ratslam_package_docs(development libratslam-dev)

if(TARGET ratslam-server)
  list(APPEND CPACK_COMPONENTS_ALL server)
  set(CPACK_DEBIAN_SERVER_PACKAGE_NAME ratslam-server)
  set(CPACK_DEBIAN_SERVER_PACKAGE_SECTION net)
  set(CPACK_COMPONENT_SERVER_DESCRIPTION
      "RatSLAM map server: stream frames, get poses, keep maps in SQLite
A gRPC service running RatSLAM (pose cells, an experience map and
two-threshold visual landmarks) for several robots at once, with its maps in
SQLite or PostgreSQL. It runs as the ratslam-server systemd service,
configured in /etc/ratslam/server.pbtxt, with its maps in /var/lib/ratslam.")
  # useradd and groupadd (passwd); dpkg-statoverride and deb-systemd-helper are essential.
  set(CPACK_DEBIAN_SERVER_PACKAGE_DEPENDS "passwd")
  set(CPACK_DEBIAN_SERVER_PACKAGE_SUGGESTS "ratslam-tools")
  set(CPACK_DEBIAN_SERVER_PACKAGE_CONTROL_EXTRA
      ${PROJECT_SOURCE_DIR}/packaging/debian/postinst ${PROJECT_SOURCE_DIR}/packaging/debian/prerm
      ${PROJECT_SOURCE_DIR}/packaging/debian/postrm ${PROJECT_SOURCE_DIR}/packaging/debian/conffiles)
  # Only in the package (EXCLUDE_FROM_ALL): `cmake --install` to a prefix leaves /etc and
  # /lib alone.
  install(FILES ${PROJECT_SOURCE_DIR}/packaging/ratslam-server.service DESTINATION /lib/systemd/system
          COMPONENT server EXCLUDE_FROM_ALL)
  install(FILES ${PROJECT_SOURCE_DIR}/packaging/server.pbtxt DESTINATION /etc/ratslam
          COMPONENT server EXCLUDE_FROM_ALL)
  install(FILES ${PROJECT_SOURCE_DIR}/docs/operations.md DESTINATION ${CMAKE_INSTALL_DATAROOTDIR}/doc/ratslam-server
          COMPONENT server EXCLUDE_FROM_ALL)
  ratslam_package_docs(server ratslam-server)
endif()
if(TARGET ratslam-map)
  list(APPEND CPACK_COMPONENTS_ALL programs)
  set(CPACK_DEBIAN_PROGRAMS_PACKAGE_NAME ratslam-tools)
  set(CPACK_DEBIAN_PROGRAMS_PACKAGE_SECTION science)
  set(CPACK_COMPONENT_PROGRAMS_DESCRIPTION
      "RatSLAM map server's command-line tools
ratslam-client (stream frames, query and manage maps), ratslam-map (inspect,
export and import map databases), ratslam-eval (reproduce the paper's tables
and figures on KITTI, TUM RGB-D, Nordland, image folders and video),
ratslam-sim and ratslam-load, with the example configs.")
  set(CPACK_DEBIAN_PROGRAMS_PACKAGE_SUGGESTS "python3-matplotlib, python3-numpy")
  ratslam_package_docs(programs ratslam-tools)
endif()
if(TARGET ratslam-ros-bridge)
  list(APPEND CPACK_COMPONENTS_ALL ros_bridge)
  set(CPACK_DEBIAN_ROS_BRIDGE_PACKAGE_NAME ratslam-ros-bridge)
  set(CPACK_COMPONENT_ROS_BRIDGE_DESCRIPTION
      "RatSLAM map server's ROS 1 bridge
A ROS 1 node that streams a robot's camera and odometry topics to a RatSLAM
map server and publishes the poses it answers with.")
  ratslam_package_docs(ros_bridge ratslam-ros-bridge)
endif()
include(CPack)
