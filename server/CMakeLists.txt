# The server process: configuration, the runtime that owns gRPC and HTTP, and `main`.
# (Pipeline, sessions and auth join this library in later issues.)
mapserver_library(mapserver_server SOURCES
  config.cc
  server.cc
)
target_link_libraries(mapserver_server
  PUBLIC mapserver_core mapserver_dynamics_estimators
  PRIVATE mapserver_api gRPC::grpc++ gRPC::grpc++_reflection PkgConfig::HTTPLIB
          spdlog::spdlog nlohmann_json::nlohmann_json)

mapserver_executable(mapserver SOURCES main.cc)
target_link_libraries(mapserver PRIVATE mapserver_server spdlog::spdlog CLI11::CLI11 Threads::Threads)
