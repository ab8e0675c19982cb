# mapeval: thesis-style evaluations (ch. 6.4, 7.4.3, 7.4.5), and the tests of its parts.
mapserver_library(mapserver_eval SOURCES
  dynamics_source.cc
  eval_scans.cc
  synthetic_scene.cc
  synthetic_export.cc
  breakpoint_protocol.cc
  actuality.cc
  dynamics_eval.cc
  dynamics_command.cc
)
target_link_libraries(mapserver_eval PUBLIC mapserver_mapping mapserver_readers mapserver_dynamics_estimators
  mapserver_map_evidence_fit mapserver_cnn_dataset
  nlohmann_json::nlohmann_json Threads::Threads PRIVATE ${OpenCV_LIBS})
target_include_directories(mapserver_eval SYSTEM PRIVATE ${OpenCV_INCLUDE_DIRS})

# mapeval osm (thesis ch. 3.5): OSM localization on the real KITTI drive with synthetic scans.
mapserver_library(mapserver_osm_eval SOURCES osm_eval.cc osm_command.cc)
target_link_libraries(mapserver_osm_eval PUBLIC mapserver_localization mapserver_planning mapserver_readers
  nlohmann_json::nlohmann_json Threads::Threads PRIVATE ${OpenCV_LIBS})
target_include_directories(mapserver_osm_eval SYSTEM PRIVATE ${OpenCV_INCLUDE_DIRS})

# mapeval lidar-odometry (issue 20): LiDAR odometry on real scans against their ground truth.
mapserver_library(mapserver_odometry_eval SOURCES odometry_eval.cc pose_sets.cc lidar_odometry_command.cc)
target_link_libraries(mapserver_odometry_eval PUBLIC mapserver_registration mapserver_readers nlohmann_json::nlohmann_json)

# mapeval localize (issue 20): localization in the server's own 3D map on real scans.
mapserver_library(mapserver_localize_eval SOURCES localize_command.cc)
target_link_libraries(mapserver_localize_eval PUBLIC mapserver_odometry_eval mapserver_pipeline nlohmann_json::nlohmann_json)

mapserver_executable(mapeval SOURCES mapeval.cc)
target_link_libraries(mapeval PRIVATE mapserver_eval mapserver_osm_eval mapserver_odometry_eval mapserver_localize_eval mapserver_mapping mapserver_readers
  CLI11::CLI11 nlohmann_json::nlohmann_json)
target_compile_definitions(mapeval PRIVATE MAPSERVER_DEFAULT_DATA_DIR="${MAPSERVER_DATA_DIR}")

mapserver_test(synthetic_scene_test SOURCES synthetic_scene_test.cc LIBS mapserver_eval)
mapserver_test(dynamics_source_test SOURCES dynamics_source_test.cc LIBS mapserver_eval)

# Smoke test: runs the binary (MAPSERVER_BIN_DIR) on the real scans and checks its JSON.
mapserver_test(mapeval_smoke_test SOURCES mapeval_smoke_test.cc LIBS nlohmann_json::nlohmann_json)
target_compile_definitions(mapeval_smoke_test PRIVATE MAPSERVER_DEFAULT_BIN_DIR="${CMAKE_BINARY_DIR}/bin")
add_dependencies(mapeval_smoke_test mapeval)
mapserver_test(dynamics_eval_test SOURCES dynamics_eval_test.cc LIBS mapserver_eval)
mapserver_test(eval_scans_test SOURCES eval_scans_test.cc LIBS mapserver_eval)
mapserver_test(osm_smoke_test SOURCES osm_smoke_test.cc LIBS nlohmann_json::nlohmann_json mapserver_readers mapserver_localization)
target_compile_definitions(osm_smoke_test PRIVATE MAPSERVER_DEFAULT_BIN_DIR="${CMAKE_BINARY_DIR}/bin")
add_dependencies(osm_smoke_test mapeval)
