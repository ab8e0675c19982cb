# Tests of the server's map runtime (recovery, flushing, robots) and of the admin and map
# services over a real loopback gRPC channel (the server started in-process on free ports).
mapserver_test(map_runtime_test SOURCES map_runtime_test.cc
  LIBS mapserver_runtime mapserver_readers)

mapserver_test(map_services_test SOURCES map_services_test.cc
  LIBS mapserver_server mapserver_runtime mapserver_proto mapserver_readers gRPC::grpc++
       octomap octomath)
target_include_directories(map_services_test SYSTEM PRIVATE ${OCTOMAP_INCLUDE_DIRS})

mapserver_test(ingest_hub_test SOURCES ingest_hub_test.cc LIBS mapserver_ingest)

# The HTTP mirror of the queries over a real loopback HTTP connection, against the gRPC answers.
mapserver_test(http_api_test SOURCES http_api_test.cc
  LIBS mapserver_server mapserver_api mapserver_runtime mapserver_ingest mapserver_proto
       mapserver_readers gRPC::grpc++ PkgConfig::HTTPLIB nlohmann_json::nlohmann_json)

# The event-driven HTTP front itself over raw loopback sockets (timeouts, limits, streams).
mapserver_test(http_server_test SOURCES http_server_test.cc LIBS mapserver_http PkgConfig::HTTPLIB)
