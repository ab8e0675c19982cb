# The transports (server/api/): the admin and map services over a real loopback gRPC channel
# (the server started in-process on free ports), and the HTTP mirror of the queries over a real
# loopback HTTP connection, against the gRPC answers.
mapserver_test(map_services_test SOURCES map_services_test.cc
  LIBS mapserver_server mapserver_runtime mapserver_proto mapserver_readers gRPC::grpc++
       octomap octomath)
target_include_directories(map_services_test SYSTEM PRIVATE ${OCTOMAP_INCLUDE_DIRS})

mapserver_test(http_api_test SOURCES http_api_test.cc
  LIBS mapserver_server mapserver_api mapserver_runtime mapserver_ingest mapserver_proto
       mapserver_readers gRPC::grpc++ PkgConfig::HTTPLIB nlohmann_json::nlohmann_json)
