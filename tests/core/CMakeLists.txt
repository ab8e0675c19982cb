mapserver_test(core_types_test SOURCES status_test.cc dynamic_probabilities_test.cc LIBS mapserver_core)
add_subdirectory(geometry)
add_subdirectory(mapping)
add_subdirectory(dynamics)
