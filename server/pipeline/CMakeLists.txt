# The per-frame pipeline (DESIGN §2): ScanFrame decoding and validation, per-robot estimator and
# pose tracking, map integration. No transport, no storage.

# ScanFrame decoding and validation alone (proto and core only): what the ScanFrame fuzzer
# (tests/fuzz) links without the estimators and the localizer.
mapserver_library(mapserver_ingest_frame SOURCES ingest_frame.cc)
target_link_libraries(mapserver_ingest_frame PUBLIC mapserver_proto mapserver_proto_convert mapserver_core)

mapserver_library(mapserver_pipeline SOURCES robot_pipeline.cc map_static_view.cc)
target_link_libraries(mapserver_pipeline PUBLIC mapserver_ingest_frame mapserver_proto mapserver_proto_convert
  mapserver_mapping mapserver_dynamics_estimators mapserver_localization mapserver_road_classifier
  mapserver_registration)
