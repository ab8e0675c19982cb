# The service layer: what the gRPC and HTTP handlers share (ingest sessions; map, route,
# change and pose queries), on core and runtime types and the API's protobuf messages, without a
# transport (no gRPC, no HTTP).
mapserver_library(mapserver_service SOURCES
  change_feed.cc
  ingest_session.cc
  map_queries.cc
  pose_feed.cc
  route_queries.cc
)
target_link_libraries(mapserver_service
  PUBLIC mapserver_core mapserver_runtime mapserver_ingest mapserver_pipeline mapserver_proto)
