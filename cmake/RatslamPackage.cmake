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
# this build needs: the packages scripts/debian-packages-runtime.txt lists (for the
# server; tests/packages/deb_test.sh checks it). libratslam-dev's are the -dev packages
# its CMake package finds. scripts/deb-test.sh installs them into a clean Debian 12 and
# runs the service under systemd there.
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
set(CPACK_DEBIAN_PACKAGE_RELEASE 1)
set(CPACK_DEBIAN_PACKAGE_SECTION science)
set(CPACK_DEBIAN_PACKAGE_SHLIBDEPS ON)
set(CPACK_DEBIAN_PACKAGE_CONTROL_STRICT_PERMISSION ON)
set(CPACK_DEBIAN_PACKAGE_GENERATE_SHLIBS OFF)

set(CPACK_COMPONENTS_ALL development)
set(CPACK_DEBIAN_DEVELOPMENT_PACKAGE_NAME libratslam-dev)
set(CPACK_DEBIAN_DEVELOPMENT_PACKAGE_SECTION libdevel)
set(CPACK_COMPONENT_DEVELOPMENT_DESCRIPTION
    "RatSLAM engine and map server client, for C++ programs\n The static libraries ratslam::core (the RatSLAM engine with two-threshold\n visual landmarks) and ratslam::client (the map server's gRPC client), their\n headers, the protos and a CMake package: find_package(ratslam COMPONENTS client).")
# What ratslamConfig.cmake finds (static libraries bring their dependencies along).
set(ratslam_dev_depends libabsl-dev libprotobuf-dev libhwy-dev libeigen3-dev)
if(RATSLAM_BUILD_CLIENT)
  list(APPEND ratslam_dev_depends libgrpc++-dev libssl-dev protobuf-compiler-grpc)
endif()
list(JOIN ratslam_dev_depends ", " CPACK_DEBIAN_DEVELOPMENT_PACKAGE_DEPENDS)
set(CPACK_DEBIAN_DEVELOPMENT_PACKAGE_SHLIBDEPS OFF)

if(TARGET ratslam-server)
  list(APPEND CPACK_COMPONENTS_ALL server)
  set(CPACK_DEBIAN_SERVER_PACKAGE_NAME ratslam-server)
  set(CPACK_DEBIAN_SERVER_PACKAGE_SECTION net)
  set(CPACK_COMPONENT_SERVER_DESCRIPTION
      "RatSLAM map server: stream frames, get poses, keep maps in SQLite\n A gRPC service running RatSLAM (pose cells, an experience map and two-threshold\n visual landmarks) for several robots at once, with maps kept in SQLite or\n PostgreSQL. Runs as the ratslam-server systemd service, configured in\n /etc/ratslam/server.pbtxt, with its maps in /var/lib/ratslam.")
  # useradd (passwd), dpkg-statoverride and deb-systemd-helper come from essential or
  # required packages; these are only the ones a minimal system may lack.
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
endif()
if(TARGET ratslam-map)
  list(APPEND CPACK_COMPONENTS_ALL programs)
  set(CPACK_DEBIAN_PROGRAMS_PACKAGE_NAME ratslam-tools)
  set(CPACK_DEBIAN_PROGRAMS_PACKAGE_SECTION science)
  set(CPACK_COMPONENT_PROGRAMS_DESCRIPTION
      "RatSLAM map server's command-line tools\n ratslam-client (stream frames, query and manage maps), ratslam-map (inspect,\n export and import map databases), ratslam-eval (reproduce the paper's tables\n and figures on KITTI, TUM RGB-D, Nordland, image folders and video),\n ratslam-sim and ratslam-load, with the example configs.")
  set(CPACK_DEBIAN_PROGRAMS_PACKAGE_SUGGESTS "python3-matplotlib, python3-numpy")
endif()
if(TARGET ratslam-ros-bridge)
  list(APPEND CPACK_COMPONENTS_ALL ros_bridge)
  set(CPACK_DEBIAN_ROS_BRIDGE_PACKAGE_NAME ratslam-ros-bridge)
  set(CPACK_COMPONENT_ROS_BRIDGE_DESCRIPTION
      "RatSLAM map server's ROS 1 bridge\n A ROS 1 node that streams a robot's camera and odometry topics to a RatSLAM\n map server and publishes its poses.")
endif()
include(CPack)
