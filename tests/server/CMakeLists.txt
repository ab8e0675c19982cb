# Tests of the server's map runtime (recovery, flushing, robots) and of the ingest hub.
mapserver_test(map_runtime_test SOURCES map_runtime_test.cc
  LIBS mapserver_runtime mapserver_readers)

mapserver_test(ingest_hub_test SOURCES ingest_hub_test.cc LIBS mapserver_ingest)
