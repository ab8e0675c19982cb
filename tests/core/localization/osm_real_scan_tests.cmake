# The sensor model (eq. 3.3-3.7) on the real kitti00-semantic-mini scans, classified by the
# committed road model, at their OXTS GPS poses on the real Karlsruhe OSM extract (issue 6).
mapserver_test(osm_real_scan_test SOURCES ${CMAKE_CURRENT_LIST_DIR}/osm_real_scan_test.cc
  LIBS mapserver_localization mapserver_road_classifier mapserver_readers)
target_compile_definitions(osm_real_scan_test PRIVATE MAPSERVER_MODEL_DIR="${MAPSERVER_MODEL_DIR}")
