# The server process: configuration, the map runtime, the server that owns gRPC and HTTP, and
# `main`. Auth lives at the transport edge (server/api/auth.h).

# Every map as a live MultiClassMap on the embedded storage, robot registrations, recovery and
# flushing. No gRPC: the services in server/api work on it.
mapserver_library(mapserver_runtime SOURCES data_dir.cc map_runtime.cc map_roads.cc robot_registry.cc secrets.cc)
target_link_libraries(mapserver_runtime
  PUBLIC mapserver_core mapserver_mapping mapserver_storage mapserver_storage_jetstream mapserver_localization mapserver_planning
  PRIVATE spdlog::spdlog nlohmann_json::nlohmann_json OpenSSL::Crypto)

# Between the ingest sessions and the maps: per-map integrators in scan-log order, robot poses.
mapserver_library(mapserver_ingest SOURCES ingest_hub.cc cluster_sync.cc)
target_link_libraries(mapserver_ingest
  PUBLIC mapserver_runtime mapserver_pipeline
  PRIVATE spdlog::spdlog)

mapserver_library(mapserver_server SOURCES
  config.cc
  server.cc
  storage_health.cc
)
target_link_libraries(mapserver_server
  PUBLIC mapserver_core mapserver_dynamics_estimators mapserver_runtime mapserver_ingest
  PRIVATE mapserver_api mapserver_http gRPC::grpc++ gRPC::grpc++_reflection
          spdlog::spdlog nlohmann_json::nlohmann_json)

# The web viewer's built files (web/dist), served at / unless http.web_dir names another folder.
target_compile_definitions(mapserver_server PRIVATE MAPSERVER_DEFAULT_WEB_DIR="${PROJECT_SOURCE_DIR}/web/dist"
  MAPSERVER_DEFAULT_ROAD_MODEL_DIR="${MAPSERVER_MODEL_DIR}/road")

mapserver_executable(mapserver SOURCES main.cc)
target_link_libraries(mapserver PRIVATE mapserver_server spdlog::spdlog CLI11::CLI11 Threads::Threads)
