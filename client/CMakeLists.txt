# The C++ client library (MapClient) and the `mapctl` command line.
mapserver_library(mapserver_client SOURCES
  grpc_status.cc
  map_client.cc
)
target_link_libraries(mapserver_client
  PUBLIC mapserver_core
  PRIVATE mapserver_health_proto mapserver_proto gRPC::grpc++)

mapserver_executable(mapctl SOURCES mapctl.cc)
target_link_libraries(mapctl PRIVATE mapserver_client CLI11::CLI11)
