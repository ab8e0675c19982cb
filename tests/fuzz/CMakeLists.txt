# libFuzzer targets, one per input surface (docs/fuzzing.md).
#
# This file is read by two trees:
# - the fuzz tree (MAPSERVER_FUZZ=ON, preset `fuzz`, clang): `mapserver_add_fuzzer` builds the
#   target, and the seed tool is built;
# - the release tree: `mapserver_add_fuzzer` registers the short CI run of the target
#   (ctest label `fuzz`), after the test `fuzz_build` has built the fuzz tree.
#
# Adding a target: one `mapserver_add_fuzzer(name source libs...)` line below, and its seeds in
# run_fuzz.sh (`seeds_<name>`).

# Seconds each target runs in the CI test.
set(MAPSERVER_FUZZ_CI_SECONDS 30 CACHE STRING "Seconds of each fuzz target's ctest run")

if(MAPSERVER_FUZZ)
  function(mapserver_add_fuzzer name source)
    add_executable(${name} ${source})
    mapserver_warnings(${name})
    target_link_libraries(${name} PRIVATE ${ARGN})
    target_link_options(${name} PRIVATE -fsanitize=fuzzer,address,undefined)
    set_property(GLOBAL APPEND PROPERTY MAPSERVER_FUZZERS ${name})
  endfunction()
else()
  set(run_fuzz ${CMAKE_CURRENT_SOURCE_DIR}/run_fuzz.sh)
  # Configures and builds the fuzz tree (build-fuzz) with clang; every fuzz test needs it.
  # RUN_SERIAL: the build and the fuzzers take both cores, and must not share them with the
  # timing-sensitive tests.
  add_test(NAME fuzz_build
    COMMAND bash -c "cmake --preset fuzz >/dev/null && cmake --build --preset fuzz"
    WORKING_DIRECTORY ${PROJECT_SOURCE_DIR})
  set_tests_properties(fuzz_build PROPERTIES FIXTURES_SETUP fuzz_tree LABELS fuzz RUN_SERIAL TRUE)
  function(mapserver_add_fuzzer name source)
    add_test(NAME fuzz_${name}
      COMMAND bash ${run_fuzz} --seconds ${MAPSERVER_FUZZ_CI_SECONDS} ${name}
      WORKING_DIRECTORY ${PROJECT_SOURCE_DIR})
    set_tests_properties(fuzz_${name} PROPERTIES
      FIXTURES_REQUIRED fuzz_tree LABELS fuzz RUN_SERIAL TRUE
      ENVIRONMENT "MAPSERVER_DATA_DIR=${MAPSERVER_DATA_DIR}")
  endfunction()
endif()

mapserver_add_fuzzer(scan_frame_fuzzer scan_frame_fuzzer.cc mapserver_ingest_frame)
mapserver_add_fuzzer(pcd_fuzzer pcd_fuzzer.cc mapserver_readers)
mapserver_add_fuzzer(ply_fuzzer ply_fuzzer.cc mapserver_readers)
mapserver_add_fuzzer(kitti_fuzzer kitti_fuzzer.cc mapserver_readers)
mapserver_add_fuzzer(osm_import_fuzzer osm_import_fuzzer.cc mapserver_osm_import)
mapserver_add_fuzzer(block_codec_fuzzer block_codec_fuzzer.cc mapserver_mapping ZLIB::ZLIB)
mapserver_add_fuzzer(http_params_fuzzer http_params_fuzzer.cc mapserver_proto mapserver_core)
mapserver_add_fuzzer(config_fuzzer config_fuzzer.cc mapserver_dynamics_estimators mapserver_mapping
  nlohmann_json::nlohmann_json)
mapserver_add_fuzzer(ros2_bag_fuzzer ros2_bag_fuzzer.cc mapserver_rosbag)

if(MAPSERVER_FUZZ)
  # server/config.cc is compiled into its fuzzer: its library (mapserver_server) would bring
  # gRPC, HTTP and the whole runtime along.
  target_sources(config_fuzzer PRIVATE ${PROJECT_SOURCE_DIR}/server/config.cc)
  # The same for the HTTP parameter parsers: their libraries bring gRPC services, Beast and
  # the runtime.
  target_sources(http_params_fuzzer PRIVATE ${PROJECT_SOURCE_DIR}/server/api/http_params.cc
                                            ${PROJECT_SOURCE_DIR}/server/http/http_types.cc)
  target_include_directories(http_params_fuzzer PRIVATE ${PROJECT_SOURCE_DIR})

  # Writes seed inputs derived from the real data (run_fuzz.sh calls it; see docs/fuzzing.md).
  add_executable(fuzz_seed_tool seed_tool.cc seed_osm.cc)
  mapserver_warnings(fuzz_seed_tool)
  target_link_libraries(fuzz_seed_tool PRIVATE mapserver_readers mapserver_mapping mapserver_ingest_frame)
  target_include_directories(fuzz_seed_tool SYSTEM PRIVATE ${OSMIUM_INCLUDE_DIR} ${PROTOZERO_INCLUDE_DIR})
  target_link_libraries(fuzz_seed_tool PRIVATE EXPAT::EXPAT ZLIB::ZLIB BZip2::BZip2 Threads::Threads)
  target_link_options(fuzz_seed_tool PRIVATE -fsanitize=address,undefined)

  # The list run_fuzz.sh runs for `all`.
  get_property(fuzzers GLOBAL PROPERTY MAPSERVER_FUZZERS)
  list(JOIN fuzzers "\n" fuzzers_text)
  file(WRITE ${CMAKE_BINARY_DIR}/fuzz_targets.txt "${fuzzers_text}\n")
endif()
