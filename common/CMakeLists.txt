# What the client and the server share: the wire layouts they both encode or decode
# (packed_cells.h, header-only). Neither side includes the other's folders (the include check,
# ctest include_boundaries); the client still uses server/core's Status and pose types until
# they move here too.
add_library(mapserver_common INTERFACE)
target_link_libraries(mapserver_common INTERFACE mapserver_core)
