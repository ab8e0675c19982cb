# The transport edge: gRPC services (one file per service) and HTTP handlers. Converts between
# proto and core types; the only place that maps our Status to grpc::Status.
mapserver_library(mapserver_api SOURCES
  grpc_status.cc
  auth.cc
  unimplemented.cc
  raw_calls.cc
  ingest_service.cc
  map_service.cc
  localization_service.cc
  planning_service.cc
  admin_service.cc
  http_params.cc
  http_json.cc
  http_metrics.cc
  http_openapi.cc
  http_static.cc
  http_streams.cc
  http_api.cc
)
target_link_libraries(mapserver_api
  PUBLIC mapserver_core mapserver_common mapserver_proto mapserver_runtime mapserver_service mapserver_ingest mapserver_pipeline mapserver_http
         gRPC::grpc++ nlohmann_json::nlohmann_json
  PRIVATE mapserver_map_export spdlog::spdlog)
