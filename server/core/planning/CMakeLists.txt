# Route planning on the road graph (thesis ch. 3.4).
include(${CMAKE_CURRENT_SOURCE_DIR}/planning.cmake)
