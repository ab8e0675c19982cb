# ROS bags, two targets:
# - mapserver_rosbag: the project's types from a bag's messages (ros_bag.h) and the ROS 2 reader
#   (ros2_bag.h: rosbag2 in sqlite3 or MCAP storage, read with Debian's libsqlite3, libzstd,
#   liblz4 and zlib, messages with our CDR reader; no ROS 2 packages, Debian 12 has none). No ROS 1
#   dependency, so the fuzz tree builds it too.
# - mapserver_rosbag_io: ROS 1 bags with Debian's rosbag_storage and the generated message headers
#   of sensor_msgs, nav_msgs, tf2_msgs, as the same plain structs (ros_bag_io.h). C++17, because
#   those headers do not compile as C++20.
find_package(SQLite3 REQUIRED)
find_package(ZLIB REQUIRED)
pkg_check_modules(LZ4 REQUIRED IMPORTED_TARGET liblz4)

mapserver_library(mapserver_rosbag SOURCES ros_bag.cc cdr.cc ros2_bag.cc mcap_storage.cc rosbag2_compression.cc)
target_link_libraries(mapserver_rosbag PUBLIC mapserver_common Eigen3::Eigen
  PRIVATE SQLite::SQLite3 PkgConfig::ZSTD PkgConfig::LZ4 ZLIB::ZLIB)

if(MAPSERVER_FUZZ)
  return()  # the fuzz tree reads ROS 2 bags only
endif()

pkg_check_modules(ROS_SERIALIZATION REQUIRED IMPORTED_TARGET roscpp_serialization rostime roslz4 console_bridge)
find_library(ROSBAG_STORAGE_LIBRARY rosbag_storage REQUIRED)
find_library(BOOST_FILESYSTEM_LIBRARY boost_filesystem REQUIRED)
# rosbag/bag.h includes pluginlib (its encryption plugins), which Debian ships, with its own
# dependencies, one folder deeper than the include root.
find_path(ROSBAG_PLUGINLIB_INCLUDE_DIR pluginlib/class_loader.hpp PATHS /usr/include/pluginlib REQUIRED)
find_path(ROSBAG_CLASS_LOADER_INCLUDE_DIR class_loader/multi_library_class_loader.hpp PATHS /usr/include/class_loader REQUIRED)
find_path(ROSBAG_RCPPUTILS_INCLUDE_DIR rcpputils/shared_library.hpp PATHS /usr/include/rcpputils REQUIRED)
find_path(ROSBAG_RCUTILS_INCLUDE_DIR rcutils/types.h PATHS /usr/include/rcutils REQUIRED)
find_path(ROSBAG_AMENT_INDEX_INCLUDE_DIR ament_index_cpp/get_package_prefix.hpp PATHS /usr/include/ament_index_cpp REQUIRED)
find_path(ROSBAG_SENSOR_MSGS_INCLUDE_DIR sensor_msgs/PointCloud2.h REQUIRED)
find_path(ROSBAG_TF2_MSGS_INCLUDE_DIR tf2_msgs/TFMessage.h REQUIRED)
find_path(ROSBAG_NAV_MSGS_INCLUDE_DIR nav_msgs/Odometry.h REQUIRED)

add_library(mapserver_rosbag_io STATIC ros_bag_io.cc)
set_target_properties(mapserver_rosbag_io PROPERTIES CXX_STANDARD 17)
target_include_directories(mapserver_rosbag_io PUBLIC ${PROJECT_SOURCE_DIR})
target_include_directories(mapserver_rosbag_io SYSTEM PRIVATE
  ${ROSBAG_PLUGINLIB_INCLUDE_DIR} ${ROSBAG_CLASS_LOADER_INCLUDE_DIR} ${ROSBAG_RCPPUTILS_INCLUDE_DIR}
  ${ROSBAG_RCUTILS_INCLUDE_DIR} ${ROSBAG_AMENT_INDEX_INCLUDE_DIR})
target_link_libraries(mapserver_rosbag_io PRIVATE
  ${ROSBAG_STORAGE_LIBRARY} PkgConfig::ROS_SERIALIZATION ${BOOST_FILESYSTEM_LIBRARY})
mapserver_warnings(mapserver_rosbag_io)
