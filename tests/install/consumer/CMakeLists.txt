# A robot's program outside the ratslam tree, as its users write one: it finds an installed
# ratslam with find_package and links ratslam::client and ratslam::core. consumer_test.sh
# builds it against a copy installed to a temporary prefix.
cmake_minimum_required(VERSION 3.25)
project(ratslam_consumer LANGUAGES CXX)
set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)

find_package(ratslam 0.1 CONFIG REQUIRED COMPONENTS core client)

# The programs installed beside it are imported targets too, for a consumer's own tests
# that start the server.
foreach(program ratslam-server ratslam-client ratslam-map)
  if(NOT TARGET ratslam::${program})
    message(FATAL_ERROR "the package has no ratslam::${program}")
  endif()
endforeach()

add_executable(stream_frames stream_frames.cc)
target_link_libraries(stream_frames PRIVATE ratslam::client ratslam::core)
target_compile_options(stream_frames PRIVATE -Wall -Wextra -Werror)

# Every installed header compiles on its own, with only the package's include path: a
# header that needs one that was not installed fails here.
# (ratslam::proto's: a plain folder, where a file set's target wraps its own in a generator expression)
get_target_property(ratslam_include ratslam::proto INTERFACE_INCLUDE_DIRECTORIES)
list(GET ratslam_include 0 ratslam_include)
file(GLOB_RECURSE installed_headers RELATIVE "${ratslam_include}" "${ratslam_include}/*.h")
list(FILTER installed_headers EXCLUDE REGEX "\\.pb\\.h$")
list(LENGTH installed_headers header_count)
if(header_count LESS 10)
  message(FATAL_ERROR "only ${header_count} headers under ${ratslam_include}: the install is incomplete")
endif()
set(header_sources)
foreach(header IN LISTS installed_headers)
  string(MAKE_C_IDENTIFIER "${header}" stem)
  set(source "${CMAKE_CURRENT_BINARY_DIR}/headers/${stem}.cc")
  file(CONFIGURE OUTPUT "${source}" CONTENT "#include \"${header}\"\n")
  list(APPEND header_sources "${source}")
endforeach()
add_library(installed_headers OBJECT ${header_sources})
target_link_libraries(installed_headers PRIVATE ratslam::client ratslam::core)
message(STATUS "ratslam ${ratslam_VERSION} at ${ratslam_DIR}: ${header_count} headers")
