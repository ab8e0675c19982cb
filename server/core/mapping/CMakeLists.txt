# The multi-class mapping engine (thesis ch. 6, 7). No gRPC, no storage.
mapserver_library(mapserver_mapping SOURCES
  break_points.cc
  break_point_eval.cc
  map_config.cc
  cell.cc
  block.cc
  block_codec.cc
  scan_scratch.cc
  multi_class_map.cc
  region_pages.cc
  baselines.cc
  map_evidence.cc
)
target_link_libraries(mapserver_mapping PUBLIC mapserver_core Threads::Threads
  PRIVATE nlohmann_json::nlohmann_json)

mapserver_library(mapserver_map_export SOURCES export.cc)
target_link_libraries(mapserver_map_export PUBLIC mapserver_mapping PRIVATE octomap octomath)
target_include_directories(mapserver_map_export SYSTEM PRIVATE ${OCTOMAP_INCLUDE_DIRS})

# Cell bitmaps are ranked with popcount on every cell update; without the instruction GCC calls
# libgcc's __popcountdi2 (1 % of `mapbench soak`). Every x86-64 server since 2008 has it.
if(CMAKE_SYSTEM_PROCESSOR MATCHES "x86_64|AMD64")
  target_compile_options(mapserver_mapping PRIVATE -mpopcnt)
endif()
