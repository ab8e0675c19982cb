# Storage tests: the map hooks on real scans, both ScanLog/MapStore
# implementations under one typed suite (RocksDB in a temporary folder; the ScanLog also on a
# real nats-server with JetStream), crash recovery.
mapserver_test(map_hooks_test SOURCES map_hooks_test.cc LIBS mapserver_mapping mapserver_readers)
mapserver_test(storage_test SOURCES keys_test.cc storage_test.cc LIBS mapserver_storage mapserver_storage_jetstream)
# The JetStream storage's own cases: two nodes on one log and one set of buckets, odd ids, a
# server restart, leases, a 3-server cluster losing its stream leader.
mapserver_test(jetstream_storage_test SOURCES jetstream_storage_test.cc LIBS mapserver_storage_jetstream PkgConfig::NATS)
mapserver_test(recovery_test SOURCES recovery_test.cc LIBS mapserver_storage mapserver_mapping mapserver_readers)
# The acknowledged-frames ledger, and real write-ahead logs damaged under it.
mapserver_test(ack_ledger_test SOURCES ack_ledger_test.cc LIBS mapserver_storage)
