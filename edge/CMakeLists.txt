# Estimation on the robot: the server's dynamics estimators behind the client's
# IngestOptions::estimate hook (robot_estimator.h), and LiDAR odometry for replay sources without
# odometry (lidar_odometry_source.h). Above client/ and server/core/; the client library itself
# links neither.
mapserver_library(mapserver_edge SOURCES robot_estimator.cc lidar_odometry_source.cc)
target_link_libraries(mapserver_edge PUBLIC mapserver_client PRIVATE mapserver_dynamics_estimators
  mapserver_registration)
