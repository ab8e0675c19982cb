// The persistent block store of the fleet map server (DESIGN §7, §8): map records, blocks keyed
// spatially by (map, bx, by, bz) (keys.h), compare-and-set writes, region scans and a change
// stream by block version.
//
// A block's bytes are opaque here (mapping::EncodeBlock). Each stored block carries its version
// (map version of its last change) and the log position it has applied; PutBatch writes many
// blocks and then the map's counters, durably, which is what recovery starts from.
// Thread-safety: every method may be called concurrently; writes of one map are serialised and
// their CAS checks see every earlier write.
#pragma once

#include <functional>
#include <optional>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include "common/status.h"
#include "storage/types.h"

namespace mapserver::storage {

// Which process may write a map (DESIGN §8: one writer per map).
struct WriterClaim {
  bool writer = true;   // this process may write the map now
  std::string holder;   // the node that may, when not this one ("" if unknown)
  uint64_t epoch = 0;   // the writer's fencing token (0 for a store one process owns)
};

class MapStore {
 public:
  // Returns false to stop the scan early.
  using BlockVisitor = std::function<bool(const StoredBlock&)>;

  virtual ~MapStore() = default;

  // --- Map records. Errors: INVALID_ARGUMENT for a bad id; NOT_FOUND for an unknown map. ---
  // ALREADY_EXISTS when the id is taken. A new map has zero counters and no blocks.
  virtual Status CreateMap(const MapRecord& record) = 0;
  virtual StatusOr<MapRecord> GetMap(std::string_view map_id) = 0;
  // Replaces the record of an existing map (same id), durably. NOT_FOUND for an unknown map.
  virtual Status UpdateMap(const MapRecord& record) = 0;
  // All maps, ordered by the id's key (its length first, then its bytes).
  virtual StatusOr<std::vector<MapRecord>> ListMaps() = 0;
  // Removes the record, the counters and every block of the map.
  virtual Status DeleteMap(std::string_view map_id) = 0;
  virtual StatusOr<MapCounters> GetCounters(std::string_view map_id) = 0;

  // --- Blocks. Every call fails with NOT_FOUND for an unknown map. ---
  // nullopt for a block never stored.
  virtual StatusOr<std::optional<StoredBlock>> Get(std::string_view map_id, const BlockPos& pos) = 0;
  // One entry per `positions` entry, in the same order.
  virtual StatusOr<std::vector<std::optional<StoredBlock>>> MultiGet(
      std::string_view map_id, std::span<const BlockPos> positions) = 0;
  // One block, compare-and-set (BlockWrite in types.h), durable on return.
  virtual Status Put(std::string_view map_id, const BlockWrite& write) = 0;
  // All `writes` and then the map's counters: every CAS is checked first and nothing is written
  // when one fails (its error is returned). INVALID_ARGUMENT for a block listed twice;
  // FAILED_PRECONDITION when `counters` are behind the stored ones. Durable on return. The
  // counters are written last, with or after the blocks: an implementation may write a large
  // batch in parts (RocksDB does, so that the scan log's appends are not held up), so a crash
  // during PutBatch can leave some blocks newer than the stored counters; each such block is a
  // whole write, and recovery's version rule (a block skips the replayed scans it already holds)
  // makes that safe.
  // `checkpoints` (one per robot, replacing the robot's earlier one) are written with the
  // counters, atomically.
  virtual Status PutBatch(std::string_view map_id, std::span<const BlockWrite> writes,
                          const MapCounters& counters, std::span<const RobotCheckpoint> checkpoints = {}) = 0;
  // The map's robot checkpoints as the last PutBatch left them, ordered by robot id.
  virtual StatusOr<std::vector<RobotCheckpoint>> Checkpoints(std::string_view map_id) = 0;
  // The stored blocks inside `box` (corners included), in key (Morton) order.
  virtual Status ScanRegion(std::string_view map_id, const BlockBox& box, const BlockVisitor& visit) = 0;
  // The blocks whose version is greater than `since_version`, ascending by version (ties by key).
  virtual Status Changes(std::string_view map_id, uint64_t since_version, const BlockVisitor& visit) = 0;

  // Takes, or keeps, the right to write `map_id` for this process. A store that one process owns
  // always answers writer; a store that several nodes share answers writer while this node holds
  // the map's write lease (taking it when nobody does) and names the holder otherwise.
  virtual StatusOr<WriterClaim> ClaimWriter(std::string_view map_id) {
    (void)map_id;
    return WriterClaim{};
  }
};

}  // namespace mapserver::storage
