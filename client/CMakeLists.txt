# The C++ client library (MapClient, IngestSession, replay sources, the ENU map frame of
# geodetic poses) and the `mapctl` command line. GeographicLib stays inside map_frame.cc.
find_package(GeographicLib REQUIRED)

mapserver_library(mapserver_client SOURCES
  grpc_status.cc
  map_client.cc
  ingest_session.cc
  reconnect_backoff.cc
  map_frame.cc
  replay_source.cc
  rosbag_replay_source.cc
)
target_include_directories(mapserver_client SYSTEM PRIVATE ${GeographicLib_INCLUDE_DIRS})
target_link_libraries(mapserver_client
  PUBLIC mapserver_common mapserver_readers
  PRIVATE mapserver_rosbag mapserver_rosbag_io mapserver_health_proto mapserver_proto mapserver_proto_convert gRPC::grpc++
          ${GeographicLib_LIBRARIES})

mapserver_executable(mapctl SOURCES mapctl.cc mapctl_output.cc)
target_link_libraries(mapctl PRIVATE mapserver_client mapserver_edge nlohmann_json::nlohmann_json CLI11::CLI11)
# GCC 12 at -O2 reports a false "potential null pointer dereference" inside CLI11's
# detail::split (std::string relocation) when inlined here; our code is not involved.
target_compile_options(mapctl PRIVATE -Wno-null-dereference)
