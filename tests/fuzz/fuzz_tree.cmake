# The fuzz tree (MAPSERVER_FUZZ=ON, preset `fuzz`, build-fuzz/): the libFuzzer targets of this
# folder and only the libraries they link, all compiled by clang with coverage instrumentation,
# AddressSanitizer and UndefinedBehaviorSanitizer. Included from the top-level CMakeLists.txt,
# which stops right after it. See docs/fuzzing.md.

if(NOT CMAKE_CXX_COMPILER_ID STREQUAL "Clang")
  message(FATAL_ERROR "MAPSERVER_FUZZ needs clang (libFuzzer); configure with `cmake --preset fuzz`")
endif()

# Only what the fuzzed libraries need; RocksDB, spdlog, CLI11, httplib and the web viewer stay out.
find_package(Threads REQUIRED)
find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(Protobuf 3.21 REQUIRED)
find_package(gRPC REQUIRED CONFIG)  # proto/ generates the service stubs next to the messages
find_package(nlohmann_json 3.10 REQUIRED CONFIG)
find_package(LibLZMA REQUIRED)
find_package(ZLIB REQUIRED)
find_package(EXPAT REQUIRED)  # the seed tool reads and writes OSM files with libosmium
find_package(BZip2 REQUIRED)
find_package(OpenCV 4.6 REQUIRED COMPONENTS core imgproc imgcodecs ml dnn)
find_package(PkgConfig REQUIRED)
pkg_check_modules(ZSTD REQUIRED IMPORTED_TARGET libzstd)  # common/point_codec.cc

set(MAPSERVER_DATA_DIR "${CMAKE_SOURCE_DIR}/../shared/data" CACHE PATH "Folder of the shared real data sets")
set(MAPSERVER_MODEL_DIR "${CMAKE_SOURCE_DIR}/models" CACHE PATH "Folder of the trained models")

# Every object of this tree gets edge coverage for libFuzzer and both sanitizers. A UB report
# aborts (no recovery), so libFuzzer records it as a crash with its input.
add_compile_options(-fsanitize=fuzzer-no-link,address,undefined -fno-sanitize-recover=undefined
                    -fno-omit-frame-pointer
                    -fsanitize-ignorelist=${CMAKE_SOURCE_DIR}/tests/fuzz/sanitizer_ignorelist.txt)

# EXCLUDE_FROM_ALL: a library is built only when a fuzz target (or the seed tool) links it.
add_subdirectory(common EXCLUDE_FROM_ALL)
add_subdirectory(server/core EXCLUDE_FROM_ALL)
add_subdirectory(readers EXCLUDE_FROM_ALL)
add_subdirectory(proto EXCLUDE_FROM_ALL)
add_subdirectory(server/pipeline EXCLUDE_FROM_ALL)
add_subdirectory(readers/rosbag EXCLUDE_FROM_ALL)  # ROS 2 bags only (no ROS 1 in this tree)

# clang 14 warns on float -> double in Eigen constructors where GCC does not
# (-Wdouble-promotion); those files are outside this work's reach, so the warning stays a
# warning there instead of failing this tree. The readers are fixed instead.
target_compile_options(mapserver_mapping PRIVATE -Wno-error=double-promotion)
target_compile_options(mapserver_dynamics PRIVATE -Wno-error=double-promotion)

add_subdirectory(tests/fuzz)
