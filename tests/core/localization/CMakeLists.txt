include(${CMAKE_CURRENT_SOURCE_DIR}/osm_tests.cmake)
include(${CMAKE_CURRENT_SOURCE_DIR}/road_tests.cmake)
include(${CMAKE_CURRENT_SOURCE_DIR}/osm_real_scan_tests.cmake)
