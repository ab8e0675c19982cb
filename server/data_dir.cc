#include "server/data_dir.h"

#include <filesystem>
#include <system_error>
#include <utility>

namespace mapserver {

StatusOr<std::unique_ptr<storage::RocksDbStorage>> OpenDataDirStorage(const std::string& data_dir,
                                                                     storage::WalRecovery wal_recovery) {
  const std::filesystem::path folder(data_dir);
  const std::string db_dir = (folder / kDatabaseFolder).string();
  const std::string ledger_path = (folder / kAckLedgerFileName).string();
  std::error_code error;
  // RocksDB's CURRENT names the live MANIFEST: without it (the folder deleted or emptied) the
  // open below creates a new, empty database.
  const bool had_database = std::filesystem::exists(std::filesystem::path(db_dir) / "CURRENT", error);
  const bool had_ledger = std::filesystem::exists(ledger_path, error);
  if (!had_database) {
    // A data folder whose robots are registered but whose database is gone lost everything the
    // robots were told was durable: refuse rather than start empty without a word.
    if (std::filesystem::exists(folder / kRobotsFileName, error)) {
      return FailedPreconditionError("data_dir " + data_dir + ": the map database " + db_dir +
                                     " is missing or empty but " + kRobotsFileName +
                                     " registers robots: restore the database, or remove " + kRobotsFileName +
                                     " and " + kAckLedgerFileName + " to start an empty server");
    }
    // The robots are in the database now; what a lost one leaves behind is the imported robots
    // file and the ledger, which is created with the database (and removed below when that
    // creation fails).
    const bool had_migrated = std::filesystem::exists(folder / kMigratedRobotsFileName, error);
    if (had_migrated || had_ledger) {
      const std::string witness = had_migrated ? kMigratedRobotsFileName : kAckLedgerFileName;
      return FailedPreconditionError(
          "data_dir " + data_dir + ": the map database " + db_dir + " is missing or empty but " + witness +
          " shows that it existed (with the maps and the robot registrations): restore the database, or remove " +
          (had_migrated ? std::string(kMigratedRobotsFileName) + " and " : std::string()) + kAckLedgerFileName +
          " to start an empty server");
    }
  }
  storage::RocksDbOptions options;
  options.wal_recovery = wal_recovery;
  options.ack_ledger_path = ledger_path;
  auto storage = storage::RocksDbStorage::Open(db_dir, options);
  if (!storage.ok() && !had_database && !had_ledger) {
    // No database was created: the new ledger must not make the next start look like a lost one.
    std::filesystem::remove(ledger_path, error);
  }
  return storage;
}

MapRuntime::Stores StoresOf(storage::RocksDbStorage& storage) {
  return MapRuntime::Stores{.scan_log = storage.scan_log(),
                            .map_store = storage.map_store(),
                            .robot_store = storage.robot_store(),
                            .ack_ledger = storage.ack_ledger()};
}

MapRuntime::Stores StoresOf(storage::JetStreamStorage& storage) {
  return MapRuntime::Stores{
      .scan_log = *storage.scan_log, .map_store = *storage.map_store, .robot_store = *storage.robot_store};
}

StatusOr<std::unique_ptr<MapRuntime>> OpenDataDirRuntime(const MapRuntime::Options& options) {
  auto storage = OpenDataDirStorage(options.data_dir, options.wal_recovery);
  if (!storage.ok()) return storage.status();
  MapRuntime::Stores stores = StoresOf(**storage);
  stores.keep_alive = std::shared_ptr<storage::RocksDbStorage>(std::move(*storage));
  return MapRuntime::Open(options, std::move(stores));
}

}  // namespace mapserver
