// In-memory ScanLog, MapStore and RobotStore with the same semantics as the RocksDB ones, for tests and
// tools. "Durable" means "stored in this object"; nothing survives its destruction.
// Thread-safety: one mutex per object guards all state; `done` runs on the caller's thread
// before Append returns.
#pragma once

#include <map>
#include <mutex>
#include <string>
#include <utility>

#include "storage/map_store.h"
#include "storage/robot_store.h"
#include "storage/scan_log.h"

namespace mapserver::storage {

class InMemoryScanLog final : public ScanLog {
 public:
  void Append(std::string_view map_id, const FrameId& frame, std::string bytes, AppendDone done) override;
  StatusOr<std::optional<uint64_t>> LastFor(std::string_view map_id, std::string_view robot_id) override;
  StatusOr<LogPosition> LastPosition(std::string_view map_id) override;
  Status Replay(std::string_view map_id, LogPosition from_position, const RecordVisitor& visit) override;
  Status Release(std::string_view map_id, LogPosition upto_position) override;
  Status PutNote(std::string_view map_id, LogPosition position, std::string_view note) override;
  bool KeepsNotes() const override { return true; }

 private:
  struct Robot {
    uint64_t last_seq = 0;
    std::map<uint64_t, LogPosition> positions;  // seq -> position, for records still held
    std::map<uint64_t, uint64_t> gaps;          // first -> last seq of each range it skipped
  };
  struct MapLog {
    LogPosition last_position = 0;
    std::map<LogPosition, std::pair<FrameId, std::string>> records;
    std::map<LogPosition, std::string> notes;
    std::map<std::string, Robot, std::less<>> robots;
  };
  StatusOr<AppendResult> AppendLocked(std::string_view map_id, const FrameId& frame, std::string bytes);

  std::mutex mutex_;
  std::map<std::string, MapLog, std::less<>> maps_;  // guarded by mutex_
};

class InMemoryMapStore final : public MapStore {
 public:
  Status CreateMap(const MapRecord& record) override;
  StatusOr<MapRecord> GetMap(std::string_view map_id) override;
  Status UpdateMap(const MapRecord& record) override;
  StatusOr<std::vector<MapRecord>> ListMaps() override;
  Status DeleteMap(std::string_view map_id) override;
  StatusOr<MapCounters> GetCounters(std::string_view map_id) override;
  StatusOr<std::optional<StoredBlock>> Get(std::string_view map_id, const BlockPos& pos) override;
  StatusOr<std::vector<std::optional<StoredBlock>>> MultiGet(std::string_view map_id,
                                                             std::span<const BlockPos> positions) override;
  Status Put(std::string_view map_id, const BlockWrite& write) override;
  Status PutBatch(std::string_view map_id, std::span<const BlockWrite> writes, const MapCounters& counters,
                  std::span<const RobotCheckpoint> checkpoints = {}) override;
  StatusOr<std::vector<RobotCheckpoint>> Checkpoints(std::string_view map_id) override;
  Status ScanRegion(std::string_view map_id, const BlockBox& box, const BlockVisitor& visit) override;
  Status Changes(std::string_view map_id, uint64_t since_version, const BlockVisitor& visit) override;

 private:
  struct MapState {
    MapRecord record;
    MapCounters counters;
    std::map<uint64_t, StoredBlock> blocks;                // Morton code -> block
    std::map<std::pair<uint64_t, uint64_t>, bool> by_version;  // (version, Morton) -> present
    std::map<std::string, std::string> checkpoints;            // robot id -> bytes
  };
  // The state of a map, or NOT_FOUND / INVALID_ARGUMENT. Needs mutex_.
  StatusOr<MapState*> FindLocked(std::string_view map_id);
  Status WriteLocked(MapState& m, std::span<const BlockWrite> writes, std::string_view map_id);

  std::mutex mutex_;
  std::map<std::string, MapState> maps_;  // by MapPrefix(id); guarded by mutex_
};

class InMemoryRobotStore final : public RobotStore {
 public:
  Status PutAll(std::span<const RobotRecord> records) override;
  Status Delete(std::string_view map_id, std::string_view robot_id) override;
  StatusOr<std::vector<RobotRecord>> List() override;

 private:
  std::mutex mutex_;
  // By (MapPrefix(map id), MapPrefix(robot id)): the key order of the RocksDB store.
  std::map<std::pair<std::string, std::string>, RobotRecord> robots_;  // guarded by mutex_
};

}  // namespace mapserver::storage
