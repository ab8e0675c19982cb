# Dynamic-object probabilities per point (thesis ch. 4, 5, 7.3.1). No gRPC, no storage.
mapserver_library(mapserver_dynamics SOURCES range_image.cc motion_prior.cc)
target_link_libraries(mapserver_dynamics PUBLIC mapserver_core)

# Features + OpenCV ml classifiers (ch. 4.3): mapserver_dynamics_forest.
include(${CMAKE_CURRENT_SOURCE_DIR}/forest.cmake)
# CNN inference through OpenCV dnn (ch. 5.3, 7.3.1): mapserver_dynamics_cnn.
include(${CMAKE_CURRENT_SOURCE_DIR}/cnn.cmake)

# The estimators behind DynamicsEstimator and the factory (estimators.h).
mapserver_library(mapserver_dynamics_estimators SOURCES estimators.cc)
target_link_libraries(mapserver_dynamics_estimators PUBLIC mapserver_dynamics mapserver_dynamics_forest mapserver_dynamics_cnn)
target_compile_definitions(mapserver_dynamics_estimators PRIVATE MAPSERVER_DEFAULT_MODEL_DIR="${MAPSERVER_MODEL_DIR}")
target_include_directories(mapserver_dynamics_estimators SYSTEM PRIVATE ${OpenCV_INCLUDE_DIRS})
target_link_libraries(mapserver_dynamics_estimators PRIVATE ${OpenCV_LIBS})
