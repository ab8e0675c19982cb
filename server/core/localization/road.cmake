# Road / non-road classification of scans (ch. 3.3.3): per-cell features, ml::Boost classifier,
# labels and metrics. OpenCV only inside road_classifier.cc; its headers are SYSTEM.
mapserver_library(mapserver_road_classifier SOURCES
  ${CMAKE_CURRENT_LIST_DIR}/road_features.cc
  ${CMAKE_CURRENT_LIST_DIR}/road_training.cc
  ${CMAKE_CURRENT_LIST_DIR}/road_classifier.cc
)
target_include_directories(mapserver_road_classifier SYSTEM PRIVATE ${OpenCV_INCLUDE_DIRS})
target_link_libraries(mapserver_road_classifier PUBLIC mapserver_core PRIVATE ${OpenCV_LIBS})
