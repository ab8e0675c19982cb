# Estimation on the robot: the server's dynamics estimators behind the client's
# IngestOptions::estimate hook (robot_estimator.h). Above client/ and server/core/dynamics; the
# client library itself links neither.
mapserver_library(mapserver_edge SOURCES robot_estimator.cc)
target_link_libraries(mapserver_edge PUBLIC mapserver_client PRIVATE mapserver_dynamics_estimators)
