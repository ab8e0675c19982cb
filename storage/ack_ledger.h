// The acknowledged-frames ledger: per (map, robot) the last seq the server told the robot was
// durable, kept in a small append-only file beside the database and synced before the ack is
// sent. It is the independent witness of what was promised: at start a scan log that holds less
// than the ledger lost acknowledged frames (a damaged or truncated write-ahead log, which the
// database's point-in-time recovery would otherwise drop without a word).
//
// File: records of [u32 payload length][u32 CRC-32 of the payload][payload], payload = u8 map id
// length, map id, u8 robot id length, robot id, BE64 seq. The last record of a key wins (a
// lower seq after a reconciled loss is allowed). A torn or corrupt tail (a write the crash cut)
// is dropped: it was never synced, so never acknowledged. When the file grows past a limit it
// is rewritten with one record per key (temporary file, fsync, rename).
// Thread-safety: all methods may be called concurrently (one mutex).
#pragma once

#include <cstdint>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "common/status.h"

namespace mapserver::storage {

class AckLedger {
 public:
  using Key = std::pair<std::string, std::string>;  // (map id, robot id)
  struct Entry {
    std::string map_id;
    std::string robot_id;
    uint64_t seq = 0;
  };

  // Opens (creating when missing) the ledger at `path` and reads it. Errors: UNAVAILABLE naming
  // the file when it cannot be read or created.
  static StatusOr<std::unique_ptr<AckLedger>> Open(const std::string& path);
  ~AckLedger();
  AckLedger(const AckLedger&) = delete;
  AckLedger& operator=(const AckLedger&) = delete;

  // The last acknowledged seq of every key, as now.
  std::map<Key, uint64_t> Snapshot() const;
  // Records `entries` durably (one write and one fdatasync for all); the caller acknowledges
  // their frames only after OK. UNAVAILABLE naming the file otherwise.
  Status Record(const std::vector<Entry>& entries);
  // Drops the keys of `map_id` (a deleted map).
  Status ForgetMap(std::string_view map_id);

  // Bytes of valid records read at Open that were cut off by a torn or corrupt tail.
  uint64_t dropped_tail_bytes() const { return dropped_tail_bytes_; }
  const std::string& path() const { return path_; }

 private:
  AckLedger(std::string path, int fd) : path_(std::move(path)), fd_(fd) {}
  Status Load();
  Status CompactLocked();  // mutex_ held
  Status AppendLocked(const std::string& bytes);  // mutex_ held

  const std::string path_;
  int fd_ = -1;                    // guarded by mutex_
  mutable std::mutex mutex_;
  std::map<Key, uint64_t> last_;   // guarded by mutex_
  uint64_t file_bytes_ = 0;        // guarded by mutex_
  uint64_t dropped_tail_bytes_ = 0;
};

// CRC-32 (IEEE 802.3, the zlib polynomial) of `bytes`.
uint32_t Crc32(std::string_view bytes);

}  // namespace mapserver::storage
