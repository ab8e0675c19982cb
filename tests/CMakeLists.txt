include(GoogleTest)

# A unit test of ours: `mapserver_test(name SOURCES ... LIBS ...)`, registered with ctest.
# Tests find the shared real data through MAPSERVER_DATA_DIR (read in place).
function(mapserver_test name)
  cmake_parse_arguments(ARG "" "" "SOURCES;LIBS" ${ARGN})
  add_executable(${name} ${ARG_SOURCES})
  mapserver_warnings(${name})
  target_link_libraries(${name} PRIVATE ${ARG_LIBS} mapserver_testdata GTest::gtest GTest::gtest_main)
  gtest_discover_tests(${name} DISCOVERY_TIMEOUT 60
    PROPERTIES ENVIRONMENT "MAPSERVER_DATA_DIR=${MAPSERVER_DATA_DIR};MAPSERVER_BIN_DIR=${CMAKE_BINARY_DIR}/bin")
endfunction()

add_subdirectory(testdata)
add_subdirectory(common)
add_subdirectory(core)
add_subdirectory(readers)
add_subdirectory(storage)
add_subdirectory(bench)
add_subdirectory(eval)
add_subdirectory(training)
if(MAPSERVER_BUILD_SERVER)
  # Debian's python3 with python3-rosbag and the ROS messages: writes the test bags of
  # tests/client and tests/integration (client/kitti_to_rosbag.py).
  find_program(MAPSERVER_ROSBAG_PYTHON python3 PATHS /usr/bin NO_DEFAULT_PATH)
  execute_process(COMMAND ${MAPSERVER_ROSBAG_PYTHON} -c "import rosbag, sensor_msgs.msg, nav_msgs.msg, tf2_msgs.msg"
                  RESULT_VARIABLE _rosbag_python_missing OUTPUT_QUIET ERROR_QUIET)
  if(_rosbag_python_missing)
    message(FATAL_ERROR "${MAPSERVER_ROSBAG_PYTHON} cannot import rosbag and the ROS messages: run deploy/install-deps.sh")
  endif()
  add_subdirectory(integration)
  add_subdirectory(pipeline)
  add_subdirectory(server)
  add_subdirectory(service)
  add_subdirectory(api)
  add_subdirectory(http)
  add_subdirectory(client)
  add_subdirectory(edge)
endif()

# libFuzzer targets: the ctest tests (label `fuzz`) build the clang fuzz tree (build-fuzz) and
# run each target briefly; the targets themselves are built only there (docs/fuzzing.md).
add_subdirectory(fuzz)

# The web viewer in headless Chromium against the real server.
add_subdirectory(web)

# The include check: no file includes across the module boundaries of docs/architecture.md
# (the server never includes client/, the client only server/core and common/).
add_test(NAME include_boundaries
  COMMAND ${CMAKE_COMMAND} -DROOT=${PROJECT_SOURCE_DIR} -P ${PROJECT_SOURCE_DIR}/cmake/CheckIncludes.cmake)
