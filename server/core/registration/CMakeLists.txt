# Scan registration (issue 20): ICP against a voxel map of points, and LiDAR odometry on it.
mapserver_library(mapserver_registration SOURCES voxel_point_map.cc icp.cc lidar_odometry.cc map_localizer.cc deskew.cc)
target_link_libraries(mapserver_registration PUBLIC mapserver_core)
