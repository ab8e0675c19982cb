# Route planner (ch. 3.4): projection, A* vs Dijkstra vs a split-graph reference, oneway, layers, errors.
mapserver_test(route_planner_test SOURCES ${CMAKE_CURRENT_LIST_DIR}/route_planner_test.cc LIBS mapserver_planning)
