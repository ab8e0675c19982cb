mapserver_test(range_image_test SOURCES range_image_test.cc LIBS mapserver_dynamics mapserver_readers)
mapserver_test(motion_prior_test SOURCES motion_prior_test.cc LIBS mapserver_dynamics mapserver_readers)
include(${CMAKE_CURRENT_SOURCE_DIR}/forest_tests.cmake)
include(${CMAKE_CURRENT_SOURCE_DIR}/cnn_tests.cmake)
