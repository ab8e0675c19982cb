# Route planner (ch. 3.4): projection, A* vs Dijkstra vs a split-graph reference, oneway, layers, errors.
mapserver_test(route_planner_test SOURCES ${CMAKE_CURRENT_LIST_DIR}/route_planner_test.cc LIBS mapserver_planning)
# The same on the real OSM extracts through the OSM import (Karlsruhe, Monaco).
mapserver_test(route_planner_osm_test SOURCES ${CMAKE_CURRENT_LIST_DIR}/route_planner_osm_test.cc
  LIBS mapserver_planning mapserver_localization)
