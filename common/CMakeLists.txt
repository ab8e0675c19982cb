# What the client and the server share: Status, poses, scans, dynamic probabilities and the
# packed cell layout (packed_cells.h). Both link it; neither includes the other's folders (the
# include check, ctest include_boundaries).
mapserver_library(mapserver_common SOURCES
  status.cc
  dynamic_probabilities.cc
  packed_probabilities.cc
)
target_link_libraries(mapserver_common PUBLIC Eigen3::Eigen)
