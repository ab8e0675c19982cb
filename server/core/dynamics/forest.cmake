# owned by the forest work: mapserver_dynamics_forest (features.cc, point_classifier.cc)
# Features (ch. 4.3.1) and OpenCV ml classifiers (ch. 4.3.2). OpenCV stays inside the .cc files;
# its headers are SYSTEM so its warnings do not fail our build.
mapserver_library(mapserver_dynamics_forest SOURCES
  ${CMAKE_CURRENT_LIST_DIR}/features.cc
  ${CMAKE_CURRENT_LIST_DIR}/point_classifier.cc
)
target_include_directories(mapserver_dynamics_forest SYSTEM PRIVATE ${OpenCV_INCLUDE_DIRS})
target_link_libraries(mapserver_dynamics_forest PUBLIC mapserver_dynamics ${OpenCV_LIBS})
