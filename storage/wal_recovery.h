// How the embedded database treats a damaged write-ahead log when it opens (config
// storage.wal_recovery; RocksDB's WALRecoveryMode). Header-only: the config parser names the
// modes without linking the database.
// Thread-safety: value type and pure functions.
#pragma once

#include <string>
#include <string_view>
#include <vector>

#include "common/status.h"

namespace mapserver::storage {

enum class WalRecovery {
  // Replays up to the first damaged record and drops the rest: the server starts, and the
  // acknowledged-frames ledger (ack_ledger.h) tells what was lost. The default.
  kPointInTime,
  // Refuses to open on any damage (DATA_LOSS); nothing is dropped, nothing starts.
  kAbsoluteConsistency,
  // Drops only an incomplete record at the very end (a torn last write), refuses other damage.
  kTolerateCorruptedTail,
};

inline const char* WalRecoveryName(WalRecovery mode) {
  switch (mode) {
    case WalRecovery::kPointInTime: return "point_in_time";
    case WalRecovery::kAbsoluteConsistency: return "absolute_consistency";
    case WalRecovery::kTolerateCorruptedTail: return "tolerate_corrupted_tail";
  }
  return "point_in_time";
}

inline std::vector<std::string> WalRecoveryNames() {
  return {WalRecoveryName(WalRecovery::kPointInTime), WalRecoveryName(WalRecovery::kAbsoluteConsistency),
          WalRecoveryName(WalRecovery::kTolerateCorruptedTail)};
}

// INVALID_ARGUMENT naming `wal_recovery` for another name.
inline StatusOr<WalRecovery> ParseWalRecovery(std::string_view name) {
  for (WalRecovery mode :
       {WalRecovery::kPointInTime, WalRecovery::kAbsoluteConsistency, WalRecovery::kTolerateCorruptedTail}) {
    if (name == WalRecoveryName(mode)) return mode;
  }
  return InvalidArgumentError("wal_recovery: must be point_in_time, absolute_consistency or tolerate_corrupted_tail, got \"" +
                              std::string(name) + "\"");
}

}  // namespace mapserver::storage
