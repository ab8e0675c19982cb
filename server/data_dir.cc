#include "server/data_dir.h"

#include <filesystem>
#include <system_error>
#include <utility>

namespace mapserver {

StatusOr<std::unique_ptr<storage::RocksDbStorage>> OpenDataDirStorage(const std::string& data_dir,
                                                                     storage::WalRecovery wal_recovery) {
  const std::filesystem::path folder(data_dir);
  const std::string db_dir = (folder / kDatabaseFolder).string();
  std::error_code error;
  // RocksDB's CURRENT names the live MANIFEST: without it (the folder deleted or emptied) the
  // open below creates a new, empty database.
  const bool had_database = std::filesystem::exists(std::filesystem::path(db_dir) / "CURRENT", error);
  const bool had_robots = std::filesystem::exists(folder / kRobotsFileName, error);
  // A data folder whose robots are registered but whose database is gone lost everything the
  // robots were told was durable: refuse rather than start empty without a word.
  if (!had_database && had_robots) {
    return FailedPreconditionError("data_dir " + data_dir + ": the map database " + db_dir +
                                   " is missing or empty but " + kRobotsFileName +
                                   " registers robots: restore the database, or remove " + kRobotsFileName + " and " +
                                   kAckLedgerFileName + " to start an empty server");
  }
  storage::RocksDbOptions options;
  options.wal_recovery = wal_recovery;
  options.ack_ledger_path = (folder / kAckLedgerFileName).string();
  return storage::RocksDbStorage::Open(db_dir, options);
}

MapRuntime::Stores StoresOf(storage::RocksDbStorage& storage) {
  return MapRuntime::Stores{.scan_log = storage.scan_log(),
                            .map_store = storage.map_store(),
                            .ack_ledger = storage.ack_ledger()};
}

StatusOr<std::unique_ptr<MapRuntime>> OpenDataDirRuntime(const MapRuntime::Options& options) {
  auto storage = OpenDataDirStorage(options.data_dir, options.wal_recovery);
  if (!storage.ok()) return storage.status();
  MapRuntime::Stores stores = StoresOf(**storage);
  stores.keep_alive = std::shared_ptr<storage::RocksDbStorage>(std::move(*storage));
  return MapRuntime::Open(options, std::move(stores));
}

StatusOr<std::unique_ptr<MapRuntime>> MapRuntime::Open(const Options& options) { return OpenDataDirRuntime(options); }

}  // namespace mapserver
