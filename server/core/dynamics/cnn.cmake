# owned by the CNN work: mapserver_dynamics_cnn (cnn_model.cc, cnn_output_tail.cc). OpenCV stays inside the .cc files.
mapserver_library(mapserver_dynamics_cnn SOURCES ${CMAKE_CURRENT_SOURCE_DIR}/cnn_model.cc ${CMAKE_CURRENT_SOURCE_DIR}/cnn_output_tail.cc)
target_include_directories(mapserver_dynamics_cnn SYSTEM PRIVATE ${OpenCV_INCLUDE_DIRS})
target_link_libraries(mapserver_dynamics_cnn
  PUBLIC mapserver_dynamics
  PRIVATE nlohmann_json::nlohmann_json ${OpenCV_LIBS})
