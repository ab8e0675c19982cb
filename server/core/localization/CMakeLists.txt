# OSM road networks, distance fields, road classification of scans, the particle filter and its
# baselines (thesis ch. 3). Pure core: OpenCV, GeographicLib and libosmium only inside .cc files.
include(${CMAKE_CURRENT_SOURCE_DIR}/osm.cmake)   # road network, distance field, particle filter
include(${CMAKE_CURRENT_SOURCE_DIR}/road.cmake)  # road / non-road classification of scans
