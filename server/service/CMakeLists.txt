# The service layer: what the gRPC and HTTP handlers share, on core and runtime types, without a
# transport (no gRPC, no HTTP).
mapserver_library(mapserver_service SOURCES change_feed.cc)
target_link_libraries(mapserver_service PUBLIC mapserver_core mapserver_runtime)
