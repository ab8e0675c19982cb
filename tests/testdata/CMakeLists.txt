# Shared test helpers (data location, temp folders, truncated copies), linked into every test
# by mapserver_test().
mapserver_library(mapserver_testdata SOURCES testdata.cc raw_http.cc nats_server.cc)
target_link_libraries(mapserver_testdata PUBLIC mapserver_core PRIVATE mapserver_readers)
target_compile_definitions(mapserver_testdata PRIVATE
  MAPSERVER_DEFAULT_DATA_DIR="${MAPSERVER_DATA_DIR}")
