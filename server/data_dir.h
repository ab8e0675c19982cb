// The server's data folder on disk: the RocksDB database `<data_dir>/db` (scan logs, map stores,
// robot registrations) with the acknowledged-frames ledger `<data_dir>/acked.ledger` beside it,
// and the robots file of earlier versions (`robots.json`, `robots.json.migrated` once imported,
// server/robot_registry.h). The one place that opens it for a server is
// server/server.cc (MapServer owns the storage and outlives its runtime); OpenDataDirRuntime is
// the same for tests and tools that want "a data folder and a runtime on it" in one object.
// Thread-safety: free functions; what they return is as thread-safe as its type says.
#pragma once

#include <memory>
#include <string>

#include "common/status.h"
#include "server/map_runtime.h"
#include "storage/jetstream_storage.h"
#include "storage/rocksdb_storage.h"
#include "storage/wal_recovery.h"

namespace mapserver {

inline constexpr char kDatabaseFolder[] = "db";
inline constexpr char kAckLedgerFileName[] = "acked.ledger";

// Opens (creating when missing) `<data_dir>/db` with the ledger `<data_dir>/acked.ledger`.
// Errors: FAILED_PRECONDITION when the database is missing or empty (no RocksDB CURRENT) but
// the folder shows that it had one: robots.json registers robots, or robots.json.migrated or
// acked.ledger exist (an empty database would otherwise start without a word); the ledger's
// and the database's (e.g. UNAVAILABLE when another process holds the folder, DATA_LOSS for a
// damaged log with wal_recovery = absolute_consistency).
StatusOr<std::unique_ptr<storage::RocksDbStorage>> OpenDataDirStorage(const std::string& data_dir,
                                                                     storage::WalRecovery wal_recovery);

// The stores of `storage` for MapRuntime::Open; `storage` must outlive the runtime.
MapRuntime::Stores StoresOf(storage::RocksDbStorage& storage);
MapRuntime::Stores StoresOf(storage::JetStreamStorage& storage);

// For tests and tools: OpenDataDirStorage(options.data_dir, options.wal_recovery) and a runtime
// on it that owns it (closed after the runtime). Errors: those of both.
StatusOr<std::unique_ptr<MapRuntime>> OpenDataDirRuntime(const MapRuntime::Options& options);

}  // namespace mapserver
