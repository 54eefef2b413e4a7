cmake_minimum_required(VERSION 3.25)
project(ratslam VERSION 0.1.0 LANGUAGES CXX)

# Release unless the user asks otherwise: people run this on real datasets.
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)

option(RATSLAM_BUILD_TESTS "Build the GoogleTest suite" ON)
option(RATSLAM_BUILD_BENCH "Build the Google Benchmark programs" ON)
option(RATSLAM_WERROR "Treat compiler warnings in our own code as errors" OFF)
# Sanitizer builds for the tests: "address,undefined" or "thread" (scripts/test.sh runs both).
set(RATSLAM_SANITIZE "" CACHE STRING "Build everything with -fsanitize=<value>")
option(RATSLAM_FUZZ "Build the libFuzzer targets under fuzz/ (clang)" OFF)
if(RATSLAM_FUZZ)
  if(NOT CMAKE_CXX_COMPILER_ID MATCHES "Clang")
    message(FATAL_ERROR "RATSLAM_FUZZ needs clang (libFuzzer): CXX=clang++ cmake ...")
  endif()
  add_compile_options(-fsanitize=fuzzer-no-link)
endif()
if(RATSLAM_SANITIZE)
  add_compile_options(-fsanitize=${RATSLAM_SANITIZE} -fno-omit-frame-pointer -fno-sanitize-recover=all)
  add_link_options(-fsanitize=${RATSLAM_SANITIZE})
endif()

include(cmake/RatslamWarnings.cmake)

find_package(Protobuf REQUIRED)
find_package(hwy CONFIG REQUIRED)
find_package(absl CONFIG REQUIRED)
find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(OpenCV REQUIRED COMPONENTS core imgcodecs imgproc videoio)
find_package(CLI11 CONFIG REQUIRED)
find_package(nlohmann_json 3 CONFIG REQUIRED)
find_package(SQLite3 REQUIRED)
find_package(PostgreSQL REQUIRED)  # libpq, for the PostgreSQL map store
find_package(JPEG REQUIRED)
find_package(OpenSSL REQUIRED)
find_package(Boost 1.74 REQUIRED)  # Beast and Asio, header-only: the viewer's HTTP side
find_package(gRPC CONFIG REQUIRED)
find_package(spdlog CONFIG REQUIRED)
include(cmake/RatslamRos.cmake)

# Shared data (real third-party datasets) lives beside the checkout, never inside it.
set(RATSLAM_SHARED_DATA_DIR "${CMAKE_SOURCE_DIR}/../shared/data"
    CACHE PATH "Folder holding the shared test datasets (Nordland, KITTI poses, ...)")

add_subdirectory(common)
add_subdirectory(proto)
add_subdirectory(core)
add_subdirectory(storage)
add_subdirectory(server)
add_subdirectory(client)
add_subdirectory(eval)
if(RATSLAM_HAVE_ROS1_NODE)
  add_subdirectory(ros_bridge)
endif()

if(RATSLAM_BUILD_TESTS)
  enable_testing()
  find_package(GTest REQUIRED)
  add_subdirectory(tests)
endif()

if(RATSLAM_BUILD_BENCH)
  find_package(benchmark REQUIRED)
  add_subdirectory(bench)
endif()

if(RATSLAM_FUZZ)
  enable_testing()
  add_subdirectory(fuzz)
endif()
