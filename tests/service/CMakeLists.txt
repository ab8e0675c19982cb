# The service layer (server/service/) without a transport, on a real RocksDB in a temporary
# folder.
mapserver_test(ingest_session_test SOURCES ingest_session_test.cc
  LIBS mapserver_service mapserver_dynamics_estimators mapserver_proto_convert)
