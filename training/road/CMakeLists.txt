# Road classifier training (ch. 3.3.3): train_road_classifier writes models/road/road_boost.yml.gz.
# mapserver_road_dataset: labelled road cells from SemanticKITTI frames (tool and tests).
mapserver_library(mapserver_road_dataset SOURCES ${CMAKE_CURRENT_LIST_DIR}/road_dataset.cc)
target_link_libraries(mapserver_road_dataset PUBLIC mapserver_road_classifier mapserver_readers PRIVATE mapserver_dynamics)

mapserver_executable(train_road_classifier SOURCES train_road_classifier.cc)
target_link_libraries(train_road_classifier PRIVATE mapserver_road_dataset CLI11::CLI11)
target_compile_definitions(train_road_classifier PRIVATE MAPSERVER_DEFAULT_DATA_DIR="${MAPSERVER_DATA_DIR}")
# GCC 12 false positive inside CLI11 (see training/forest/CMakeLists.txt).
target_compile_options(train_road_classifier PRIVATE -Wno-null-dereference)
