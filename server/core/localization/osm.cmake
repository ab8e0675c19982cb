# OSM road network import, geodetic projection, distance fields, the particle filter and its
# baselines (thesis ch. 3.3, 3.5). libosmium, GeographicLib and OpenCV stay inside the .cc files.
# Debian's libosmium2-dev has no CMake config: its headers plus the libraries its readers need.
find_path(OSMIUM_INCLUDE_DIR osmium/osm.hpp REQUIRED)
find_path(PROTOZERO_INCLUDE_DIR protozero/pbf_reader.hpp REQUIRED)
find_package(EXPAT REQUIRED)
find_package(ZLIB REQUIRED)
find_package(BZip2 REQUIRED)
find_package(GeographicLib REQUIRED)

# The import and the projection alone (no OpenCV): what the OSM fuzzer (tests/fuzz) links.
mapserver_library(mapserver_osm_import SOURCES
  ${CMAKE_CURRENT_LIST_DIR}/geo_projection.cc
  ${CMAKE_CURRENT_LIST_DIR}/osm_import.cc
)
target_include_directories(mapserver_osm_import SYSTEM PRIVATE
  ${OSMIUM_INCLUDE_DIR} ${PROTOZERO_INCLUDE_DIR} ${GeographicLib_INCLUDE_DIRS})
target_link_libraries(mapserver_osm_import
  PUBLIC mapserver_core Eigen3::Eigen
  PRIVATE ${GeographicLib_LIBRARIES} EXPAT::EXPAT ZLIB::ZLIB BZip2::BZip2 Threads::Threads)

mapserver_library(mapserver_localization SOURCES
  ${CMAKE_CURRENT_LIST_DIR}/distance_field.cc
  ${CMAKE_CURRENT_LIST_DIR}/particle_filter.cc
  ${CMAKE_CURRENT_LIST_DIR}/osm_map.cc
)
target_include_directories(mapserver_localization SYSTEM PRIVATE ${OpenCV_INCLUDE_DIRS})
target_link_libraries(mapserver_localization
  PUBLIC mapserver_osm_import mapserver_core Eigen3::Eigen
  PRIVATE ${OpenCV_LIBS} Threads::Threads)
