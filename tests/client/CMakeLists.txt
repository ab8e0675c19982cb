# Client library and mapctl tests against an in-process fake server over loopback gRPC, and the
# ENU map frame against GeographicLib's geodesics.
find_package(GeographicLib REQUIRED)

mapserver_library(mapserver_fake_map_server SOURCES fake_map_server.cc)
target_link_libraries(mapserver_fake_map_server PUBLIC mapserver_core mapserver_proto gRPC::grpc++)

mapserver_test(client_test
  SOURCES map_client_test.cc ingest_session_test.cc mapctl_client_test.cc map_frame_test.cc
  LIBS mapserver_fake_map_server mapserver_client mapserver_readers mapserver_proto
       mapserver_integration_util nlohmann_json::nlohmann_json gRPC::grpc++
       ${GeographicLib_LIBRARIES})
target_include_directories(client_test SYSTEM PRIVATE ${GeographicLib_INCLUDE_DIRS})
# The mapctl tests run the binary: building the test builds it.
add_dependencies(client_test mapctl)

# A KITTI raw drive layout made from the real tracking files replays as the same frames.
mapserver_test(kitti_raw_replay_test SOURCES kitti_raw_replay_test.cc LIBS mapserver_client mapserver_edge mapserver_readers)

# ROS 1 bags: one converted from the real tracking frames (client/kitti_to_rosbag.py) and
# synthetic ones (make_synthetic_bags.py), written at test time by MAPSERVER_ROSBAG_PYTHON.
mapserver_test(rosbag_replay_test SOURCES rosbag_replay_test.cc LIBS mapserver_client mapserver_rosbag)
target_compile_definitions(rosbag_replay_test PRIVATE
  MAPSERVER_ROSBAG_PYTHON="${MAPSERVER_ROSBAG_PYTHON}"
  MAPSERVER_KITTI_TO_ROSBAG="${PROJECT_SOURCE_DIR}/client/kitti_to_rosbag.py"
  MAPSERVER_SYNTHETIC_BAGS="${CMAKE_CURRENT_SOURCE_DIR}/make_synthetic_bags.py")
