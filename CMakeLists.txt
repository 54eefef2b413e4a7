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

# What to build. The defaults build everything; the engine alone (RATSLAM_BUILD_SERVER,
# _CLIENT and _TOOLS off) needs Protobuf, Abseil, Highway and Eigen only, for a robot that
# links ratslam::core and nothing else.
option(RATSLAM_BUILD_SERVER "The map server and its stores: ratslam-server, ratslam-map (gRPC, SQLite, OpenCV)" ON)
option(RATSLAM_BUILD_CLIENT "The client library, ratslam::client (gRPC)" ON)
option(RATSLAM_BUILD_TOOLS
       "Datasets, evaluation and the command-line tools: ratslam-eval, ratslam-sim, ratslam-client, ratslam-load (OpenCV)" ON)
option(RATSLAM_BUILD_TESTS "Build the GoogleTest suite (all of it needs the server, the client and the tools)" ON)
option(RATSLAM_BUILD_BENCHMARKS "Build the Google Benchmark programs (need the server, the client and the tools)" ON)
# What the server and the stores can do beyond SQLite and gRPC.
option(RATSLAM_WITH_POSTGRESQL "The PostgreSQL map store, for maps shared by several servers (libpq)" ON)
option(RATSLAM_WITH_HTTP "The server's HTTP side: the web viewer and the JSON API (Boost.Beast)" ON)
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

include(GNUInstallDirs)
# Installed headers live under include/ratslam/, included as "core/engine.h" (as in the tree).
set(RATSLAM_INSTALL_INCLUDEDIR ${CMAKE_INSTALL_INCLUDEDIR}/ratslam)
include(cmake/RatslamWarnings.cmake)

# The engine's dependencies, always needed.
find_package(Protobuf REQUIRED)
find_package(hwy CONFIG REQUIRED)
find_package(absl CONFIG REQUIRED)
find_package(Eigen3 3.3 REQUIRED NO_MODULE)
# The rest only for what is built (a missing one is an error that names its option).
set(RATSLAM_BUILD_STORAGE OFF)
if(RATSLAM_BUILD_SERVER OR RATSLAM_BUILD_TOOLS)
  set(RATSLAM_BUILD_STORAGE ON)  # the tools read and write maps too (ratslam-eval --db)
endif()
if(RATSLAM_BUILD_TOOLS AND NOT RATSLAM_BUILD_CLIENT)
  message(FATAL_ERROR "RATSLAM_BUILD_TOOLS needs RATSLAM_BUILD_CLIENT (ratslam-client and ratslam-load are clients)")
endif()
if(RATSLAM_BUILD_SERVER OR RATSLAM_BUILD_CLIENT)
  find_package(gRPC CONFIG REQUIRED)
  find_package(OpenSSL REQUIRED)  # TLS, peer proofs, the SHA-256 of map files
endif()
if(RATSLAM_BUILD_SERVER OR RATSLAM_BUILD_TOOLS)
  find_package(OpenCV REQUIRED COMPONENTS core imgcodecs imgproc videoio)
  find_package(CLI11 CONFIG REQUIRED)
endif()
if(RATSLAM_BUILD_STORAGE)
  find_package(SQLite3 REQUIRED)
  if(RATSLAM_WITH_POSTGRESQL)
    find_package(PostgreSQL REQUIRED)  # libpq; -DRATSLAM_WITH_POSTGRESQL=OFF builds without the store
  endif()
endif()
if(RATSLAM_BUILD_SERVER)
  find_package(JPEG REQUIRED)
  find_package(spdlog CONFIG REQUIRED)
  if(RATSLAM_WITH_HTTP)
    find_package(Boost 1.74 REQUIRED)  # Beast and Asio, header-only; -DRATSLAM_WITH_HTTP=OFF builds without
  endif()
endif()
if(RATSLAM_BUILD_TOOLS)
  find_package(nlohmann_json 3 CONFIG REQUIRED)
  include(cmake/RatslamRos.cmake)
endif()

# Shared data (real third-party datasets) lives beside the checkout, never inside it.
set(RATSLAM_SHARED_DATA_DIR "${CMAKE_SOURCE_DIR}/../shared/data"
    CACHE PATH "Folder holding the shared test datasets (Nordland, KITTI poses, ...)")

add_subdirectory(common)
add_subdirectory(proto)
add_subdirectory(core)
if(RATSLAM_BUILD_STORAGE)
  add_subdirectory(storage)
endif()
if(RATSLAM_BUILD_SERVER)
  add_subdirectory(server)
endif()
if(RATSLAM_BUILD_CLIENT)
  add_subdirectory(client)
endif()
if(RATSLAM_BUILD_TOOLS)
  add_subdirectory(dataset)
  add_subdirectory(sim)
  add_subdirectory(cli)
  add_subdirectory(eval)
  if(RATSLAM_HAVE_ROS1_NODE)
    add_subdirectory(ros_bridge)
  endif()
endif()

# The whole suite needs every part; without one, only the engine's tests are built.
set(RATSLAM_BUILD_EVERYTHING OFF)
if(RATSLAM_BUILD_SERVER AND RATSLAM_BUILD_CLIENT AND RATSLAM_BUILD_TOOLS)
  set(RATSLAM_BUILD_EVERYTHING ON)
endif()

if(RATSLAM_BUILD_TESTS)
  enable_testing()
  find_package(GTest REQUIRED)
  add_subdirectory(tests)
endif()

if(RATSLAM_BUILD_BENCHMARKS AND RATSLAM_BUILD_EVERYTHING)
  find_package(benchmark REQUIRED)
  add_subdirectory(bench)
elseif(RATSLAM_BUILD_BENCHMARKS)
  message(STATUS "Benchmarks: not built (they need RATSLAM_BUILD_SERVER, _CLIENT and _TOOLS)")
endif()

if(RATSLAM_FUZZ)
  if(NOT RATSLAM_BUILD_EVERYTHING)
    message(FATAL_ERROR "RATSLAM_FUZZ needs RATSLAM_BUILD_SERVER, _CLIENT and _TOOLS")
  endif()
  enable_testing()
  add_subdirectory(fuzz)
endif()

include(cmake/RatslamInstall.cmake)
# The Debian packages, where the tree has what they are made of (the Docker image's build
# stage copies only the programs' sources).
if(EXISTS ${PROJECT_SOURCE_DIR}/packaging/debian/changelog)
  include(cmake/RatslamPackage.cmake)
endif()
