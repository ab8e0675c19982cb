# Training labels derived from the map of an unlabelled drive (self-supervision, issue 19).
mapserver_library(mapserver_map_labels SOURCES map_labels.cc)
target_link_libraries(mapserver_map_labels PUBLIC mapserver_mapping mapserver_readers)

mapserver_executable(derive_map_labels SOURCES derive_map_labels.cc)
target_link_libraries(derive_map_labels PRIVATE mapserver_map_labels CLI11::CLI11 nlohmann_json::nlohmann_json)
target_compile_definitions(derive_map_labels PRIVATE MAPSERVER_DEFAULT_DATA_DIR="${MAPSERVER_DATA_DIR}")
