# Dynamic-object probabilities per point (thesis ch. 4, 5, 7.3.1). No gRPC, no storage.
mapserver_library(mapserver_dynamics SOURCES range_image.cc)
target_link_libraries(mapserver_dynamics PUBLIC mapserver_core)
