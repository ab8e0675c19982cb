# Integration tests: the real mapserver and mapctl binaries over loopback gRPC and HTTP.
# (config_test is a unit test of server/config; it lives here until tests/ gets a server/
# folder.)

# The reflection protocol messages the tests use (the server has gRPC's own copy).
add_library(mapserver_test_reflection_proto STATIC)
protobuf_generate(TARGET mapserver_test_reflection_proto LANGUAGE cpp
  PROTOS reflection_subset.proto)
protobuf_generate(TARGET mapserver_test_reflection_proto LANGUAGE grpc
  PROTOS reflection_subset.proto
  GENERATE_EXTENSIONS .grpc.pb.h .grpc.pb.cc
  PLUGIN "protoc-gen-grpc=$<TARGET_FILE:gRPC::grpc_cpp_plugin>")
target_include_directories(mapserver_test_reflection_proto SYSTEM PUBLIC
  ${CMAKE_CURRENT_BINARY_DIR})
target_link_libraries(mapserver_test_reflection_proto PUBLIC protobuf::libprotobuf gRPC::grpc++)

# Child-process helpers, reusable by later crash and restart tests.
mapserver_library(mapserver_integration_util SOURCES server_process.cc raw_grpc.cc)
target_link_libraries(mapserver_integration_util PUBLIC mapserver_common mapserver_client gRPC::grpc++)
target_compile_definitions(mapserver_integration_util PRIVATE
  MAPSERVER_DEFAULT_BIN_DIR="$<TARGET_FILE_DIR:mapserver>")

mapserver_test(server_integration_test
  SOURCES server_test.cc startup_test.cc mapctl_test.cc
  LIBS mapserver_integration_util mapserver_client mapserver_proto mapserver_health_proto
       mapserver_test_reflection_proto PkgConfig::HTTPLIB gRPC::grpc++)
target_compile_definitions(server_integration_test PRIVATE
  MAPSERVER_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
# The tests run the binaries: building the test builds them.
add_dependencies(server_integration_test mapserver mapctl)

mapserver_test(server_config_test SOURCES config_test.cc
  LIBS mapserver_server nlohmann_json::nlohmann_json)
target_compile_definitions(server_config_test PRIVATE
  MAPSERVER_SOURCE_DIR="${PROJECT_SOURCE_DIR}")

# The ingest path end to end with the real binaries and the real tracking scans (slow: ~1 min).
mapserver_test(ingest_integration_test SOURCES ingest_test.cc
  LIBS mapserver_integration_util mapserver_client mapserver_proto_convert mapserver_readers mapserver_mapping
       PkgConfig::HTTPLIB nlohmann_json::nlohmann_json)
add_dependencies(ingest_integration_test mapserver mapctl)

# storage.engine "jetstream": two servers, one after the other, on one real nats-server.
mapserver_test(jetstream_engine_test SOURCES jetstream_engine_test.cc
  LIBS mapserver_integration_util mapserver_client PkgConfig::HTTPLIB)
add_dependencies(jetstream_engine_test mapserver mapctl)

# Tokens, TLS, limits and bad input against the real binaries (gRPC and HTTP over loopback).
mapserver_test(security_integration_test SOURCES security_test.cc
  LIBS mapserver_integration_util mapserver_client mapserver_proto PkgConfig::HTTPLIB gRPC::grpc++)
add_dependencies(security_integration_test mapserver mapctl)

# The README's run command without the real data (the synthetic scene), end to end.
mapserver_test(demo_integration_test SOURCES demo_test.cc
  LIBS mapserver_integration_util PkgConfig::HTTPLIB nlohmann_json::nlohmann_json)
target_compile_definitions(demo_integration_test PRIVATE MAPSERVER_SOURCE_DIR="${PROJECT_SOURCE_DIR}")
add_dependencies(demo_integration_test mapserver mapctl mapeval)

# The OSM road network in the server: routes (gRPC and HTTP), GeoJSON, localization of real scans.
mapserver_test(osm_server_integration_test SOURCES osm_server_test.cc
  LIBS mapserver_integration_util mapserver_client mapserver_proto mapserver_readers PkgConfig::HTTPLIB
       nlohmann_json::nlohmann_json gRPC::grpc++)
add_dependencies(osm_server_integration_test mapserver)

# The map frame is ENU at the map origin, end to end: real tracking frames replayed by mapctl
# (base_geodetic against each OXTS fix) and the real OXTS of drive 0028 with synthetic scans on
# the real OSM roads (~30 s).
find_package(GeographicLib REQUIRED)
mapserver_test(map_frame_integration_test SOURCES map_frame_test.cc
  LIBS mapserver_integration_util mapserver_client mapserver_readers PkgConfig::HTTPLIB
       nlohmann_json::nlohmann_json ${GeographicLib_LIBRARIES})
target_include_directories(map_frame_integration_test SYSTEM PRIVATE ${GeographicLib_INCLUDE_DIRS})
add_dependencies(map_frame_integration_test mapserver mapctl)

# A replay outlasts a server killed and restarted on the same ports (~30 s).
mapserver_test(restart_integration_test SOURCES restart_test.cc
  LIBS mapserver_integration_util mapserver_client mapserver_readers)
add_dependencies(restart_integration_test mapserver mapctl)

# The hardening probe: 200 idle, 50 streaming and 20 trickling HTTP connections beside fast
# /healthz and region answers, then the header timeout closing the idle and trickling ones but
# not the streams (~12 s).
mapserver_test(http_probe_integration_test SOURCES http_probe_test.cc
  LIBS mapserver_integration_util mapserver_client mapserver_readers PkgConfig::HTTPLIB)
add_dependencies(http_probe_integration_test mapserver mapctl)

# Region and costmap answers stay bounded over +-1e9 m: capped pages that hold every cell once,
# the server's RSS under concurrent huge reads, costmap bands of rows (real frames, ~50 s).
mapserver_test(bounded_answers_integration_test SOURCES bounded_answers_test.cc
  LIBS mapserver_integration_util mapserver_client mapserver_readers PkgConfig::HTTPLIB
       nlohmann_json::nlohmann_json)
add_dependencies(bounded_answers_integration_test mapserver mapctl)

# A damaged write-ahead log under the real server: lost acknowledged frames are reported (log,
# /readyz, metric, DATA_LOSS to the robot), or refused by config; a deleted database is refused.
mapserver_test(corruption_integration_test SOURCES corruption_test.cc
  LIBS mapserver_integration_util PkgConfig::HTTPLIB)
add_dependencies(corruption_integration_test mapserver mapctl)

# A table of bad inputs per interface (gRPC services, HTTP API, config file, data directory,
# mapctl) against the real binaries: each asserts its status and the field it names; with
# MAPSERVER_BAD_INPUTS_TABLE=FILE the answers are written as docs/bad-inputs.md's table (~1 min).
mapserver_test(bad_inputs_integration_test SOURCES bad_inputs_test.cc
  LIBS mapserver_integration_util mapserver_client mapserver_proto nlohmann_json::nlohmann_json gRPC::grpc++
  PkgConfig::ZSTD)
add_dependencies(bad_inputs_integration_test mapserver mapctl)

# Cluster mode: two mapservers on one nats-server share a map (one writes, both answer) and
# one takes it over when the other is killed.
mapserver_test(cluster_test SOURCES cluster_test.cc
  LIBS mapserver_integration_util mapserver_client PkgConfig::HTTPLIB)
add_dependencies(cluster_test mapserver mapctl)

# Cluster mode under 20 rounds of faults: 3 nats-server (3 replicas) + 3 mapserver nodes, two
# robots, kill -9 of writers, of NATS servers and of robot clients, writers paused past their
# lease; every acknowledged frame integrated once and every node equal to one RocksDB node's map.
mapserver_test(cluster_fault_test SOURCES cluster_fault_test.cc
  LIBS mapserver_integration_util mapserver_client PkgConfig::HTTPLIB)
add_dependencies(cluster_fault_test mapserver mapctl)

# deploy/cluster: the systemd units pass `systemd-analyze verify`, and run-local.sh brings up 3
# nats-server + 2 mapserver nodes on loopback until every /readyz says ready, then stops them.
add_test(NAME cluster_systemd_units
  COMMAND ${PROJECT_SOURCE_DIR}/deploy/cluster/verify-units.sh $<TARGET_FILE:mapserver>)
add_test(NAME cluster_local_script
  COMMAND sh -c "rm -rf '${CMAKE_BINARY_DIR}/cluster-local-test' && '${PROJECT_SOURCE_DIR}/deploy/cluster/run-local.sh' --nodes 2 --dir '${CMAKE_BINARY_DIR}/cluster-local-test' --base-port 21222 --check")
set_tests_properties(cluster_local_script PROPERTIES ENVIRONMENT "MAPSERVER_BIN=$<TARGET_FILE:mapserver>" TIMEOUT 300)

# The same real frames as a tracking folder, a KITTI raw drive and converted ROS 1 and ROS 2 bags, each
# replayed by mapctl into a running server: the maps compared cell by cell (~1 min).
mapserver_test(replay_formats_integration_test SOURCES replay_formats_test.cc
  LIBS mapserver_integration_util mapserver_client mapserver_readers)
target_compile_definitions(replay_formats_integration_test PRIVATE
  MAPSERVER_ROSBAG_PYTHON="${MAPSERVER_ROSBAG_PYTHON}"
  MAPSERVER_KITTI_TO_ROSBAG="${PROJECT_SOURCE_DIR}/client/kitti_to_rosbag.py")
add_dependencies(replay_formats_integration_test mapserver mapctl)
