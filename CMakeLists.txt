cmake_minimum_required(VERSION 3.25)
# C is enabled because dependency configs (PCL's VTK among them) probe it.
project(mapserver VERSION 0.1.0 LANGUAGES C CXX)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
set(CMAKE_RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bin)
list(APPEND CMAKE_MODULE_PATH ${CMAKE_SOURCE_DIR}/cmake /usr/share/cmake/geographiclib)

option(MAPSERVER_BUILD_TESTS "Build the unit and integration tests" ON)
option(MAPSERVER_BUILD_SERVER "Build the API, server and client (off: core, readers and their tests only)" ON)
option(MAPSERVER_SANITIZE "Build with AddressSanitizer and UndefinedBehaviorSanitizer" OFF)
option(MAPSERVER_FUZZ "Build only the libFuzzer targets of tests/fuzz and the libraries they link (clang; preset fuzz)" OFF)

include(MapserverTargets)

# The fuzz tree (build-fuzz, docs/fuzzing.md) is a tree of its own: it sets up its dependencies,
# sanitizers and subfolders itself and builds nothing else.
if(MAPSERVER_FUZZ)
  include(${CMAKE_SOURCE_DIR}/tests/fuzz/fuzz_tree.cmake)
  return()
endif()

find_package(Threads REQUIRED)
find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(Protobuf 3.21 REQUIRED)
find_package(gRPC REQUIRED CONFIG)
find_package(spdlog REQUIRED CONFIG)
find_package(CLI11 REQUIRED CONFIG)
find_package(nlohmann_json 3.10 REQUIRED CONFIG)
find_package(octomap REQUIRED CONFIG)
find_package(LibLZMA REQUIRED)
# Debian's librocksdb-dev (7.8) ships a CMake config (RocksDB::rocksdb-shared) and a rocksdb.pc.
find_package(RocksDB 7 REQUIRED CONFIG)
find_package(OpenCV 4.6 REQUIRED COMPONENTS core imgproc imgcodecs ml dnn)
find_package(PkgConfig REQUIRED)
pkg_check_modules(HTTPLIB REQUIRED IMPORTED_TARGET cpp-httplib)
pkg_check_modules(ZSTD REQUIRED IMPORTED_TARGET libzstd)
# The HTTP front: Boost.Beast / Asio (header-only) and OpenSSL (TLS, token hashes).
find_package(Boost 1.74 REQUIRED)
find_package(OpenSSL 3 REQUIRED)

if(MAPSERVER_SANITIZE)
  add_compile_options(-fsanitize=address,undefined -fno-omit-frame-pointer)
  add_link_options(-fsanitize=address,undefined)
endif()

# Where tests and tools find the shared real data (read in place, never copied).
set(MAPSERVER_DATA_DIR "${CMAKE_SOURCE_DIR}/../shared/data" CACHE PATH "Folder of the shared real data sets")
# Where the trained default models live (committed, small).
set(MAPSERVER_MODEL_DIR "${CMAKE_SOURCE_DIR}/models" CACHE PATH "Folder of the trained models")

add_subdirectory(common)
add_subdirectory(server/core)
add_subdirectory(readers)
add_subdirectory(training)
add_subdirectory(storage)
if(MAPSERVER_BUILD_SERVER)
  add_subdirectory(proto)
  add_subdirectory(server/pipeline)
  add_subdirectory(server/http)
  add_subdirectory(server/service)
  add_subdirectory(server/api)
  add_subdirectory(server)
  add_subdirectory(readers/rosbag)
  add_subdirectory(client)
  add_subdirectory(edge)
endif()

if(MAPSERVER_BUILD_TESTS)
  enable_testing()
  find_package(GTest REQUIRED)
  add_subdirectory(tests)
endif()

# The browser viewer (web/dist, built by vite; see web/CMakeLists.txt).
add_subdirectory(web)
