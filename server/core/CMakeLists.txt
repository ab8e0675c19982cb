# The algorithms. Pure C++ on Eigen and std types: no gRPC, HTTP or storage may be linked here.
# Status, poses, scans and dynamic probabilities come from common/ (shared with the client).
mapserver_library(mapserver_core INTERFACE)
target_link_libraries(mapserver_core INTERFACE mapserver_common Eigen3::Eigen)
add_subdirectory(mapping)
add_subdirectory(dynamics)
add_subdirectory(localization)
add_subdirectory(planning)
add_subdirectory(registration)
