# Tests of the server's map runtime (recovery, flushing, robots) and of the ingest hub.
mapserver_test(map_runtime_test SOURCES map_runtime_test.cc
  LIBS mapserver_runtime mapserver_readers)

# Storage faults under the runtime (storage/fault_injection.h): failed syncs, a full disk, a
# flush torn by a crash, slow writes.
mapserver_test(fault_injection_test SOURCES fault_injection_test.cc
  LIBS mapserver_runtime mapserver_readers)

mapserver_test(ingest_hub_test SOURCES ingest_hub_test.cc LIBS mapserver_ingest)
