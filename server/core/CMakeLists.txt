# The algorithms. Pure C++ on Eigen and std types: no gRPC, HTTP or storage may be linked here.
mapserver_library(mapserver_core SOURCES
  status.cc
  dynamic_probabilities.cc
)
target_link_libraries(mapserver_core PUBLIC Eigen3::Eigen)
add_subdirectory(mapping)
add_subdirectory(dynamics)
add_subdirectory(localization)
add_subdirectory(planning)
