# Tests of the OSM road network, projection, distance field and particle filter (thesis ch. 3).
find_package(GeographicLib REQUIRED)
find_package(ZLIB REQUIRED)
mapserver_test(osm_localization_test
  SOURCES
    ${CMAKE_CURRENT_LIST_DIR}/geo_projection_test.cc
    ${CMAKE_CURRENT_LIST_DIR}/distance_field_test.cc
    ${CMAKE_CURRENT_LIST_DIR}/osm_import_test.cc
    ${CMAKE_CURRENT_LIST_DIR}/particle_filter_test.cc
  LIBS mapserver_localization ${GeographicLib_LIBRARIES} ZLIB::ZLIB)
