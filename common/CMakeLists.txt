# What the client and the server share: Status, poses, scans, dynamic probabilities, the packed
# cell layout (packed_cells.h) and the point encodings of ScanFrame (point_codec.h, libzstd).
# Both link it; neither includes the other's folders (the include check, ctest
# include_boundaries).
mapserver_library(mapserver_common SOURCES
  status.cc
  dynamic_probabilities.cc
  packed_probabilities.cc
  point_codec.cc
)
target_link_libraries(mapserver_common PUBLIC Eigen3::Eigen PRIVATE PkgConfig::ZSTD)
