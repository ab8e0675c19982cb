#include "storage/fault_injection.h"

#include <thread>
#include <utility>

namespace mapserver::storage {

// ---------------------------------------------------------------------------------------------
// FaultSwitches

Status FaultSwitches::CheckCall() const {
  if (crashed_) return UnavailableError("injected crash");
  return Status::Ok();
}

std::pair<std::function<void()>, std::function<void()>> FaultSwitches::TakeCountersReadHooks() {
  std::lock_guard lock(mutex_);
  return {std::exchange(before_counters_read_, nullptr), std::exchange(after_counters_read_, nullptr)};
}

Status FaultSwitches::CheckWrite() {
  MAPSERVER_RETURN_IF_ERROR(CheckCall());
  if (disk_full_) {
    refused_writes_.fetch_add(1);
    return ResourceExhaustedError("injected disk full");
  }
  return Status::Ok();
}

bool FaultSwitches::TakeSyncFailure() {
  int left = failing_syncs_.load();
  while (left > 0) {
    if (failing_syncs_.compare_exchange_weak(left, left - 1)) {
      failed_syncs_.fetch_add(1);
      return true;
    }
  }
  return false;
}

bool FaultSwitches::TakeTear(size_t& blocks_written) {
  std::lock_guard lock(mutex_);
  if (!tear_next_batch_) return false;
  if (whole_batches_before_tear_ > 0) {
    --whole_batches_before_tear_;
    return false;
  }
  tear_next_batch_ = false;
  blocks_written = torn_batch_blocks_;
  return true;
}

void FaultSwitches::Delay() const {
  // A simulated slow disk, not a wait for anything.
  const int64_t delay_us = write_delay_us_.load();
  if (delay_us > 0) std::this_thread::sleep_for(std::chrono::microseconds(delay_us));
}

// ---------------------------------------------------------------------------------------------
// FaultInjectionScanLog

void FaultInjectionScanLog::Append(std::string_view map_id, const FrameId& frame, std::string bytes,
                                   AppendDone done) {
  faults_.Delay();
  if (Status refused = faults_.CheckWrite(); !refused.ok()) {
    done(std::move(refused));
    return;
  }
  if (faults_.TakeSyncFailure()) {
    done(UnavailableError("injected sync failure"));
    return;
  }
  base_.Append(map_id, frame, std::move(bytes), std::move(done));
}

StatusOr<std::optional<uint64_t>> FaultInjectionScanLog::LastFor(std::string_view map_id, std::string_view robot_id) {
  MAPSERVER_RETURN_IF_ERROR(faults_.CheckCall());
  return base_.LastFor(map_id, robot_id);
}

StatusOr<LogPosition> FaultInjectionScanLog::LastPosition(std::string_view map_id) {
  MAPSERVER_RETURN_IF_ERROR(faults_.CheckCall());
  return base_.LastPosition(map_id);
}

Status FaultInjectionScanLog::Replay(std::string_view map_id, LogPosition from_position, const RecordVisitor& visit) {
  MAPSERVER_RETURN_IF_ERROR(faults_.CheckCall());
  return base_.Replay(map_id, from_position, visit);
}

Status FaultInjectionScanLog::Release(std::string_view map_id, LogPosition upto_position) {
  MAPSERVER_RETURN_IF_ERROR(faults_.CheckWrite());
  return base_.Release(map_id, upto_position);
}

Status FaultInjectionScanLog::PutNote(std::string_view map_id, LogPosition position, std::string_view note) {
  MAPSERVER_RETURN_IF_ERROR(faults_.CheckWrite());
  return base_.PutNote(map_id, position, note);
}

// ---------------------------------------------------------------------------------------------
// FaultInjectionMapStore

Status FaultInjectionMapStore::CreateMap(const MapRecord& record) {
  MAPSERVER_RETURN_IF_ERROR(faults_.CheckWrite());
  return base_.CreateMap(record);
}

StatusOr<MapRecord> FaultInjectionMapStore::GetMap(std::string_view map_id) {
  MAPSERVER_RETURN_IF_ERROR(faults_.CheckCall());
  return base_.GetMap(map_id);
}

Status FaultInjectionMapStore::UpdateMap(const MapRecord& record) {
  MAPSERVER_RETURN_IF_ERROR(faults_.CheckWrite());
  return base_.UpdateMap(record);
}

StatusOr<std::vector<MapRecord>> FaultInjectionMapStore::ListMaps() {
  MAPSERVER_RETURN_IF_ERROR(faults_.CheckCall());
  return base_.ListMaps();
}

Status FaultInjectionMapStore::DeleteMap(std::string_view map_id) {
  MAPSERVER_RETURN_IF_ERROR(faults_.CheckWrite());
  return base_.DeleteMap(map_id);
}

StatusOr<MapCounters> FaultInjectionMapStore::GetCounters(std::string_view map_id) {
  MAPSERVER_RETURN_IF_ERROR(faults_.CheckCall());
  auto [before, after] = faults_.TakeCountersReadHooks();
  if (before) before();
  auto counters = base_.GetCounters(map_id);
  if (after) after();
  if (counters.ok() && faults_.counters_absent_) return MapCounters{};
  return counters;
}

StatusOr<std::optional<StoredBlock>> FaultInjectionMapStore::Get(std::string_view map_id, const BlockPos& pos) {
  MAPSERVER_RETURN_IF_ERROR(faults_.CheckCall());
  return base_.Get(map_id, pos);
}

StatusOr<std::vector<std::optional<StoredBlock>>> FaultInjectionMapStore::MultiGet(
    std::string_view map_id, std::span<const BlockPos> positions) {
  MAPSERVER_RETURN_IF_ERROR(faults_.CheckCall());
  return base_.MultiGet(map_id, positions);
}

Status FaultInjectionMapStore::Put(std::string_view map_id, const BlockWrite& write) {
  faults_.Delay();
  MAPSERVER_RETURN_IF_ERROR(faults_.CheckWrite());
  return base_.Put(map_id, write);
}

Status FaultInjectionMapStore::PutBatch(std::string_view map_id, std::span<const BlockWrite> writes,
                                        const MapCounters& counters, std::span<const RobotCheckpoint> checkpoints) {
  faults_.Delay();
  MAPSERVER_RETURN_IF_ERROR(faults_.CheckWrite());
  size_t blocks_written = 0;
  if (!faults_.TakeTear(blocks_written)) return base_.PutBatch(map_id, writes, counters, checkpoints);
  // The first blocks reach the disk, each whole; the counters and checkpoints never do.
  for (size_t i = 0; i < writes.size() && i < blocks_written; ++i) {
    const Status put = base_.Put(map_id, writes[i]);
    if (!put.ok()) {
      faults_.Crash();
      return put;
    }
  }
  faults_.Crash();
  return UnavailableError("injected crash");
}

StatusOr<std::vector<RobotCheckpoint>> FaultInjectionMapStore::Checkpoints(std::string_view map_id) {
  MAPSERVER_RETURN_IF_ERROR(faults_.CheckCall());
  return base_.Checkpoints(map_id);
}

Status FaultInjectionMapStore::ScanRegion(std::string_view map_id, const BlockBox& box, const BlockVisitor& visit) {
  MAPSERVER_RETURN_IF_ERROR(faults_.CheckCall());
  return base_.ScanRegion(map_id, box, visit);
}

Status FaultInjectionMapStore::Changes(std::string_view map_id, uint64_t since_version, const BlockVisitor& visit) {
  MAPSERVER_RETURN_IF_ERROR(faults_.CheckCall());
  return base_.Changes(map_id, since_version, visit);
}

}  // namespace mapserver::storage
