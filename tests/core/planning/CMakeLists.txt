include(${CMAKE_CURRENT_SOURCE_DIR}/planning_tests.cmake)
