mapserver_executable(mapbench SOURCES mapbench.cc robot_replay.cc fleet_bench.cc scaleout_bench.cc changes_bench.cc frames_bench.cc city_bench.cc)
target_link_libraries(mapbench PRIVATE PkgConfig::HTTPLIB mapserver_testdata mapserver_integration_util mapserver_server mapserver_client mapserver_edge mapserver_proto gRPC::grpc++ spdlog::spdlog mapserver_mapping mapserver_readers mapserver_dynamics_estimators ${OpenCV_LIBS} octomap octomath
  CLI11::CLI11 nlohmann_json::nlohmann_json)
target_include_directories(mapbench SYSTEM PRIVATE ${OCTOMAP_INCLUDE_DIRS} ${OpenCV_INCLUDE_DIRS})
target_compile_definitions(mapbench PRIVATE MAPSERVER_DEFAULT_DATA_DIR="${MAPSERVER_DATA_DIR}")

# Smoke test: the benchmark runs end to end on a real scan and prints its JSON (no timing asserted).
add_test(NAME mapbench_integrate_smoke
  COMMAND mapbench integrate --resolutions 0.4 --repeat 1 --json)
set_tests_properties(mapbench_integrate_smoke PROPERTIES
  ENVIRONMENT "MAPSERVER_DATA_DIR=${MAPSERVER_DATA_DIR}"
  PASS_REGULAR_EXPRESSION "\"speedup_vs_octomap_1_thread\"")

add_test(NAME mapbench_dynamics_smoke COMMAND mapbench dynamics --repeat 1 --json)
set_tests_properties(mapbench_dynamics_smoke PROPERTIES
  ENVIRONMENT "MAPSERVER_DATA_DIR=${MAPSERVER_DATA_DIR}"
  PASS_REGULAR_EXPRESSION "\"range_image_and_modalities\"")

# Fleet smoke test: 1 robot, 10 real frames at 5x real time through the whole server; checks the
# JSON has its figures (no timing asserted).
add_test(NAME mapbench_fleet_smoke COMMAND mapbench fleet --robots 1 --frames 10 --rate 5 --json)
set_tests_properties(mapbench_fleet_smoke PROPERTIES
  ENVIRONMENT "MAPSERVER_DATA_DIR=${MAPSERVER_DATA_DIR}"
  PASS_REGULAR_EXPRESSION "\"sustained_frames_per_s\"")

# The same with the robots estimating (ScanFrame.probabilities): every frame must be acked
# durable (the server accepts the robots' probabilities) and the robots' cost reported.
add_test(NAME mapbench_fleet_edge_smoke
  COMMAND mapbench fleet --robots 1 --frames 10 --rate 5 --estimate-on-client --json)
set_tests_properties(mapbench_fleet_edge_smoke PROPERTIES
  ENVIRONMENT "MAPSERVER_DATA_DIR=${MAPSERVER_DATA_DIR}"
  PASS_REGULAR_EXPRESSION "\"client_estimate_ms_per_frame\": [0-9].*\"frames_acked\": 10,")

# The same with 16-beam sensors (scans DERIVED from the HDL-64's): the robots and the server take
# the 16-row models, and every frame is acked durable.
add_test(NAME mapbench_fleet_16_beams_smoke
  COMMAND mapbench fleet --robots 1 --frames 10 --rate 5 --estimate-on-client --beams 16 --json)
set_tests_properties(mapbench_fleet_16_beams_smoke PROPERTIES
  ENVIRONMENT "MAPSERVER_DATA_DIR=${MAPSERVER_DATA_DIR}"
  PASS_REGULAR_EXPRESSION "\"beams\": 16,.*\"frames_acked\": 10,")

# The same on storage.engine jetstream (a nats-server started by the bench): every frame acked
# durable through the JetStream scan log and the nats-server's CPU reported.
add_test(NAME mapbench_fleet_jetstream_smoke
  COMMAND mapbench fleet --robots 1 --frames 10 --rate 5 --estimator all-static --storage-engine jetstream --json)
set_tests_properties(mapbench_fleet_jetstream_smoke PROPERTIES
  ENVIRONMENT "MAPSERVER_DATA_DIR=${MAPSERVER_DATA_DIR}"
  PASS_REGULAR_EXPRESSION "\"frames_acked\": 10,.*\"jetstream_server_cpu_ms_per_frame\": [0-9]")

# Scale-out smoke test: both layouts (1 node, 2 nodes pinned to a core each) on a nats-server, 4
# real frames per map; checks the JSON has the ratio (no speed asserted: a shared 2-core host).
add_test(NAME mapbench_scaleout_smoke
  COMMAND mapbench scaleout --frames 4 --rate 2 --estimator all-static --json)
set_tests_properties(mapbench_scaleout_smoke PROPERTIES
  ENVIRONMENT "MAPSERVER_DATA_DIR=${MAPSERVER_DATA_DIR}"
  PASS_REGULAR_EXPRESSION "\"two_nodes_over_one_node\": [0-9]")

# Change-stream smoke test: 2 real frames, every form read after each; checks the JSON has its
# figures (no size asserted).
add_test(NAME mapbench_changes_smoke COMMAND mapbench changes --frames 2 --estimator all-static --json)
set_tests_properties(mapbench_changes_smoke PROPERTIES
  ENVIRONMENT "MAPSERVER_DATA_DIR=${MAPSERVER_DATA_DIR}"
  PASS_REGULAR_EXPRESSION "\"grpc_keys_only\"")

# Point-encoding smoke test: 3 real frames through every encoding; checks the JSON has its
# figures (no size or time asserted).
add_test(NAME mapbench_frames_smoke COMMAND mapbench frames --frames 3 --zstd-levels 1 --json)
set_tests_properties(mapbench_frames_smoke PROPERTIES
  ENVIRONMENT "MAPSERVER_DATA_DIR=${MAPSERVER_DATA_DIR}"
  PASS_REGULAR_EXPRESSION "\"int16-delta-zstd level 1\".*\"max_error_m\"")

# Bounded-memory smoke test: 2 short laps with a 4 MiB budget; the two maps must be identical
# (exit code 2 otherwise) and the JSON must have its figures (no RSS or time asserted).
add_test(NAME mapbench_city_smoke COMMAND mapbench city --laps 2 --frames 4 --budget-mb 4 --queries 4 --json)
set_tests_properties(mapbench_city_smoke PROPERTIES
  ENVIRONMENT "MAPSERVER_DATA_DIR=${MAPSERVER_DATA_DIR}"
  PASS_REGULAR_EXPRESSION "\"maps_identical\": true")
