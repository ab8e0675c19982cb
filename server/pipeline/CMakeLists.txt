# The per-frame pipeline (DESIGN §2): ScanFrame decoding and validation, per-robot estimator and
# pose tracking, map integration. No transport, no storage.
mapserver_library(mapserver_pipeline SOURCES ingest_frame.cc robot_pipeline.cc)
target_link_libraries(mapserver_pipeline PUBLIC mapserver_proto mapserver_proto_convert mapserver_mapping
  mapserver_dynamics_estimators mapserver_localization mapserver_road_classifier)
