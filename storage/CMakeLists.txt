# Storage: the ScanLog, MapStore and RobotStore interfaces, an in-memory implementation (tests),
# the RocksDB one (the embedded default) and fault-injecting wrappers (crash and error tests).
# Plain bytes and structs: no proto, no gRPC, no mapping.
mapserver_library(mapserver_storage SOURCES
  ack_ledger.cc
  fault_injection.cc
  keys.cc
  scan_log.cc
  memory_storage.cc
  rocksdb_storage.cc
)
target_link_libraries(mapserver_storage PUBLIC mapserver_common Threads::Threads PRIVATE RocksDB::rocksdb-shared)

# The scan log on NATS JetStream (cluster mode, issue 18): its own library, so that only what uses
# it links the NATS client.
# (pkg-config: Debian's cnats CMake config names a static library the package does not ship.)
pkg_check_modules(NATS REQUIRED IMPORTED_TARGET GLOBAL libnats)
mapserver_library(mapserver_storage_jetstream SOURCES jetstream_common.cc jetstream_scan_log.cc jetstream_map_store.cc)
target_link_libraries(mapserver_storage_jetstream PUBLIC mapserver_storage PRIVATE PkgConfig::NATS)
