// The embedded default storage (DESIGN §7): one RocksDB database under a data folder holding
// the scan logs and the map stores of all maps and the registered robots, in column families
//   log        map prefix + BE64 position                    -> robot id, BE64 seq, frame bytes
//   log_index  map prefix + robot id + BE64 seq              -> BE64 position (records still held)
//   blocks     map prefix + BE64 Morton(bx, by, bz) (keys.h) -> BE64 version, BE64 applied, bytes
//   versions   map prefix + BE64 version + BE64 Morton       -> "" (the change stream's index)
//   meta       'M' map prefix -> map record; 'C' map prefix -> counters;
//              'N' map prefix -> last log position; 'R' map prefix + robot id -> BE64 seq, BE64 pos;
//              'G' map prefix + robot id + BE64 first seq -> BE64 last seq (skipped seqs);
//              'S' map prefix + robot id -> robot checkpoint;
//              'A' map prefix + robot id -> registered robot (robot_store.h, value opaque);
//              'P' map prefix + BE64 position -> note beside a log record (ScanLog::PutNote)
//
// Durability: every log append, every block write and every robot record is a WriteBatch written with
// WriteOptions::sync (the WAL is fsynced) before it is acknowledged. Group commit: appends are
// queued, and one writer thread turns everything queued into one batch and one synced write, so
// N concurrent appends cost one fsync. Release writes unsynced (a lost trim is redone later and
// replay starts from the map's applied position anyway).
// Errors: RocksDB statuses become ours (IO error -> UNAVAILABLE, corruption -> DATA_LOSS, no
// space -> RESOURCE_EXHAUSTED, ...) with the operation and the database folder in the message.
// Thread-safety: all methods of scan_log(), map_store() and robot_store() may be called concurrently; the
// object must outlive every call and is closed by its destructor, which first finishes the
// appends already queued.
#pragma once

#include <cstddef>
#include <memory>
#include <string>
#include <string_view>
#include <vector>

#include "common/status.h"
#include "storage/map_store.h"
#include "storage/robot_store.h"
#include "storage/scan_log.h"
#include "storage/wal_recovery.h"

namespace mapserver::storage {

class AckLedger;

struct RocksDbOptions {
  // fsync the WAL before acknowledging (off only for benchmarks of the non-durable path).
  bool sync = true;
  WalRecovery wal_recovery = WalRecovery::kPointInTime;
  // The acknowledged-frames ledger (ack_ledger.h) the scan log records every group in before it
  // acknowledges; "" for none (tests, tools).
  std::string ack_ledger_path;
  // Group commit limits: records and bytes per synced log write.
  size_t max_batch_records = 512;
  size_t max_batch_bytes = size_t{64} << 20;
};

class RocksDbStorage {
 public:
  // Opens (creating when missing) the database in `dir`. Errors: the mapped RocksDB status,
  // e.g. UNAVAILABLE when another process holds the folder's lock.
  static StatusOr<std::unique_ptr<RocksDbStorage>> Open(const std::string& dir,
                                                        const RocksDbOptions& options = {});
  ~RocksDbStorage();
  RocksDbStorage(const RocksDbStorage&) = delete;
  RocksDbStorage& operator=(const RocksDbStorage&) = delete;

  ScanLog& scan_log();
  MapStore& map_store();
  RobotStore& robot_store();
  // Null without an ack_ledger_path.
  AckLedger* ack_ledger();
  // Synced log writes done so far (each covers one group of appends).
  uint64_t log_writes() const;

 private:
  struct Impl;
  explicit RocksDbStorage(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

}  // namespace mapserver::storage
