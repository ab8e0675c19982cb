// Plain types shared by the storage interfaces (scan_log.h, map_store.h). No proto, no gRPC:
// frames and blocks are opaque bytes here (the block codec lives in server/core/mapping).
// Thread-safety: value types.
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <string_view>

#include "common/status.h"

namespace mapserver::storage {

// Position of a record in one map's scan log: 1 for the first record ever appended, +1 per
// stored record, never reused (not after Release either). 0 means "none" / "before the first".
using LogPosition = uint64_t;

// A frame's idempotency key (DESIGN §8): the robot and its per-robot sequence number (>= 1,
// strictly increasing over the robot's life).
struct FrameId {
  std::string robot_id;
  uint64_t seq = 0;
  bool operator==(const FrameId&) const = default;
};

struct AppendResult {
  // Where the record is; for a duplicate, where the original is (0 when the original was
  // already released from the log).
  LogPosition position = 0;
  bool duplicate = false;  // the frame was durable before this append; nothing was stored
};

// One record as Replay delivers it; `bytes` and `note` are valid during the callback only.
struct LogRecord {
  LogPosition position = 0;
  FrameId frame;
  std::string_view bytes;
  // The note kept beside the record (ScanLog::PutNote); empty when none.
  std::string_view note;
};

// Block coordinates of a map (cells of kBlockSide^3); each axis in [-2^20, 2^20).
struct BlockPos {
  int32_t x = 0, y = 0, z = 0;
  bool operator==(const BlockPos&) const = default;
};
inline constexpr int32_t kBlockPosLimit = 1 << 20;

// An axis-aligned box of blocks, both corners included.
struct BlockBox {
  BlockPos min, max;
  bool Contains(const BlockPos& p) const {
    return p.x >= min.x && p.x <= max.x && p.y >= min.y && p.y <= max.y && p.z >= min.z && p.z <= max.z;
  }
};

struct MapRecord {
  std::string id;        // 1..255 bytes
  std::string name;
  std::string metadata;  // opaque to storage (e.g. a serialized map config)
  bool operator==(const MapRecord&) const = default;
};

// The map-wide counters stored after a batch of blocks (MapStore::PutBatch): every logged frame
// up to `applied` is in the stored blocks.
struct MapCounters {
  uint32_t scans = 0;
  uint64_t version = 0;
  LogPosition applied = 0;
  bool operator==(const MapCounters&) const = default;
};

// What a robot's pipeline needs to continue after the map's applied log position (its
// estimator history, pose tracker, latest pose): opaque bytes stored with the map's counters, so
// that recovery resumes exactly where the stored map is (server/ingest_hub.h).
struct RobotCheckpoint {
  std::string robot_id;
  std::string bytes;
  bool operator==(const RobotCheckpoint&) const = default;
};

struct StoredBlock {
  BlockPos pos;
  uint64_t version = 0;      // map version of the block's last change
  LogPosition applied = 0;   // the last log position whose frame the block holds
  std::string bytes;         // opaque (mapping::EncodeBlock)
};

// A write of one block. Compare-and-set: when `expected_version` is set, the stored version
// (0 for an absent block) must equal it, else ABORTED. Always: `version` must not be below the
// stored version (a stale writer cannot roll a block back), else FAILED_PRECONDITION. An equal
// version rewrites the block (an idempotent re-flush).
struct BlockWrite {
  BlockPos pos;
  std::optional<uint64_t> expected_version;
  uint64_t version = 0;
  LogPosition applied = 0;
  std::string bytes;
};

// INVALID_ARGUMENT naming `what` unless 1 <= id.size() <= 255.
Status ValidateId(std::string_view what, std::string_view id);
// INVALID_ARGUMENT unless every axis is in [-2^20, 2^20).
Status ValidateBlockPos(const BlockPos& p);
Status ValidateBlockBox(const BlockBox& box);
std::string ToString(const BlockPos& p);

// The CAS rules of BlockWrite against the stored version (nullopt: no stored block).
Status CheckBlockWrite(std::string_view map_id, const BlockWrite& w, std::optional<uint64_t> stored);
// Counters may only move forward: FAILED_PRECONDITION when `next` is behind `stored`.
Status CheckCounters(std::string_view map_id, const MapCounters& next, const MapCounters& stored);

}  // namespace mapserver::storage
