// Fault-injecting wrappers of a ScanLog and a MapStore for crash and error tests, in the spirit
// of LevelDB's FaultInjectionTestEnv: every call goes to the wrapped store unless a switch of
// the shared FaultSwitches says otherwise.
//
// - FailNextSyncs(n): the next n appends fail as a failed fsync would: `done` gets UNAVAILABLE
//   "injected sync failure" and nothing is stored.
// - SetDiskFull(true): every write (append, release, map record, block put, batch) fails with
//   RESOURCE_EXHAUSTED "injected disk full" and stores nothing, until SetDiskFull(false).
//   Reads still work.
// - TearNextBatch(k, n): after n whole ones (default 0), the next PutBatch stores only the
//   first k of its block writes (each a
//   whole block, as RocksDB's chunked batches leave them), not the counters nor the
//   checkpoints, and then the store acts as crashed: that call and every later call of both
//   wrappers fail with UNAVAILABLE "injected crash" (the wrapped stores are what a restart
//   finds).
// - SetWriteDelay(d): every append, put and batch waits `d` before it goes on (a slow disk).
// - AroundNextCountersRead(before, after): the next GetCounters runs `before` just before it
//   reads and `after` just after (either may be empty), once: another node's write at that
//   point, for tests of reads that race a writer.
// - SetCountersAnsweredAbsent(true): every GetCounters answers the counters of a map never
//   flushed (zeros), as a server that lags or recovers answers "no such key".
//
// Thread-safety: the switches may be flipped from any thread while the wrappers are in use;
// the wrappers are as thread-safe as the stores they wrap. The switches and the wrapped stores
// must outlive the wrappers.
#pragma once

#include <atomic>
#include <chrono>
#include <cstddef>
#include <cstdint>
#include <functional>
#include <mutex>
#include <utility>

#include "common/status.h"
#include "storage/map_store.h"
#include "storage/scan_log.h"

namespace mapserver::storage {

class FaultSwitches {
 public:
  void FailNextSyncs(int n) { failing_syncs_ = n; }
  void SetDiskFull(bool full) { disk_full_ = full; }
  // `batches_first`: that many PutBatch calls go through whole before the torn one.
  void TearNextBatch(size_t blocks_written, int batches_first = 0) {
    std::lock_guard lock(mutex_);
    tear_next_batch_ = true;
    torn_batch_blocks_ = blocks_written;
    whole_batches_before_tear_ = batches_first;
  }
  void SetWriteDelay(std::chrono::microseconds delay) { write_delay_us_ = delay.count(); }
  void AroundNextCountersRead(std::function<void()> before, std::function<void()> after) {
    std::lock_guard lock(mutex_);
    before_counters_read_ = std::move(before);
    after_counters_read_ = std::move(after);
  }

  void SetCountersAnsweredAbsent(bool absent) { counters_absent_ = absent; }

  bool crashed() const { return crashed_.load(); }
  // Appends failed by FailNextSyncs, and writes refused for the full disk, so far.
  uint64_t failed_syncs() const { return failed_syncs_.load(); }
  uint64_t refused_writes() const { return refused_writes_.load(); }

 private:
  friend class FaultInjectionScanLog;
  friend class FaultInjectionMapStore;

  // The error of the next write, OK to go on: the crash, then the full disk.
  Status CheckWrite();
  Status CheckCall() const;
  // True when this append is one of those to fail its sync (and counts it).
  bool TakeSyncFailure();
  // The number of blocks a torn PutBatch writes, when the next batch is to be torn.
  bool TakeTear(size_t& blocks_written);
  void Crash() { crashed_ = true; }
  void Delay() const;
  // The hooks of AroundNextCountersRead, cleared (empty when none is set).
  std::pair<std::function<void()>, std::function<void()>> TakeCountersReadHooks();

  std::atomic<int> failing_syncs_{0};
  std::atomic<bool> disk_full_{false};
  std::atomic<bool> crashed_{false};
  std::atomic<bool> counters_absent_{false};
  std::atomic<int64_t> write_delay_us_{0};
  std::atomic<uint64_t> failed_syncs_{0};
  std::atomic<uint64_t> refused_writes_{0};
  std::mutex mutex_;
  bool tear_next_batch_ = false;  // guarded by mutex_
  size_t torn_batch_blocks_ = 0;  // guarded by mutex_
  int whole_batches_before_tear_ = 0;  // guarded by mutex_
  std::function<void()> before_counters_read_;  // guarded by mutex_
  std::function<void()> after_counters_read_;   // guarded by mutex_
};

class FaultInjectionScanLog final : public ScanLog {
 public:
  FaultInjectionScanLog(ScanLog& base, FaultSwitches& faults) : base_(base), faults_(faults) {}

  void Append(std::string_view map_id, const FrameId& frame, std::string bytes, AppendDone done) override;
  StatusOr<std::optional<uint64_t>> LastFor(std::string_view map_id, std::string_view robot_id) override;
  StatusOr<LogPosition> LastPosition(std::string_view map_id) override;
  Status Replay(std::string_view map_id, LogPosition from_position, const RecordVisitor& visit) override;
  Status Release(std::string_view map_id, LogPosition upto_position) override;
  Status PutNote(std::string_view map_id, LogPosition position, std::string_view note) override;
  bool KeepsNotes() const override { return base_.KeepsNotes(); }

 private:
  ScanLog& base_;
  FaultSwitches& faults_;
};

class FaultInjectionMapStore final : public MapStore {
 public:
  FaultInjectionMapStore(MapStore& base, FaultSwitches& faults) : base_(base), faults_(faults) {}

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
  MapStore& base_;
  FaultSwitches& faults_;
};

}  // namespace mapserver::storage
