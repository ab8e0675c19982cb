# The map-evidence fusion's fit and the map-aware pass (shared with mapeval dynamics).
mapserver_library(mapserver_map_evidence_fit SOURCES map_evidence_fit.cc)
target_link_libraries(mapserver_map_evidence_fit PUBLIC mapserver_mapping mapserver_readers mapserver_dynamics_estimators)

mapserver_executable(train_map_evidence SOURCES train_map_evidence.cc)
target_link_libraries(train_map_evidence PRIVATE mapserver_map_evidence_fit mapserver_cnn_dataset CLI11::CLI11
  nlohmann_json::nlohmann_json)
target_compile_definitions(train_map_evidence PRIVATE MAPSERVER_DEFAULT_DATA_DIR="${MAPSERVER_DATA_DIR}"
  MAPSERVER_MODEL_DIR="${MAPSERVER_MODEL_DIR}")
