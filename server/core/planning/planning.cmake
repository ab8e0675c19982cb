# Route planning on the road graph (thesis ch. 3.4): closest-segment index, A* / Dijkstra.
mapserver_library(mapserver_planning SOURCES
  ${CMAKE_CURRENT_LIST_DIR}/segment_index.cc
  ${CMAKE_CURRENT_LIST_DIR}/route_planner.cc
)
target_link_libraries(mapserver_planning PUBLIC mapserver_core)
