#include "storage/memory_storage.h"

#include <iterator>
#include <set>

#include "storage/keys.h"

namespace mapserver::storage {

// ---------------------------------------------------------------------------------------------
// InMemoryScanLog

StatusOr<AppendResult> InMemoryScanLog::AppendLocked(std::string_view map_id, const FrameId& frame,
                                                     std::string bytes) {
  MapLog& log = maps_[std::string(map_id)];
  auto robot_it = log.robots.find(frame.robot_id);
  if (robot_it == log.robots.end()) robot_it = log.robots.emplace(frame.robot_id, Robot{}).first;
  Robot& robot = robot_it->second;
  if (frame.seq <= robot.last_seq) {
    auto original = robot.positions.find(frame.seq);
    if (original != robot.positions.end()) return AppendResult{original->second, true};
    auto gap = robot.gaps.upper_bound(frame.seq);
    if (gap != robot.gaps.begin() && frame.seq <= std::prev(gap)->second) {
      return InvalidArgumentError(SkippedSeqMessage(frame.seq, robot.last_seq));
    }
    return AppendResult{0, true};
  }
  if (frame.seq > robot.last_seq + 1) robot.gaps.emplace(robot.last_seq + 1, frame.seq - 1);
  const LogPosition position = ++log.last_position;
  log.records.emplace(position, std::make_pair(frame, std::move(bytes)));
  robot.last_seq = frame.seq;
  robot.positions.emplace(frame.seq, position);
  return AppendResult{position, false};
}

void InMemoryScanLog::Append(std::string_view map_id, const FrameId& frame, std::string bytes,
                             AppendDone done) {
  const Status valid = ValidateAppend(map_id, frame);
  if (!valid.ok()) {
    done(valid);
    return;
  }
  StatusOr<AppendResult> result = [&] {
    std::lock_guard lock(mutex_);
    return AppendLocked(map_id, frame, std::move(bytes));
  }();
  done(std::move(result));
}

StatusOr<std::optional<uint64_t>> InMemoryScanLog::LastFor(std::string_view map_id,
                                                           std::string_view robot_id) {
  std::lock_guard lock(mutex_);
  auto m = maps_.find(map_id);
  if (m == maps_.end()) return std::optional<uint64_t>{};
  auto r = m->second.robots.find(robot_id);
  if (r == m->second.robots.end() || r->second.last_seq == 0) return std::optional<uint64_t>{};
  return std::optional<uint64_t>{r->second.last_seq};
}

StatusOr<LogPosition> InMemoryScanLog::LastPosition(std::string_view map_id) {
  std::lock_guard lock(mutex_);
  auto m = maps_.find(map_id);
  return m == maps_.end() ? LogPosition{0} : m->second.last_position;
}

Status InMemoryScanLog::Replay(std::string_view map_id, LogPosition from_position,
                               const RecordVisitor& visit) {
  // A copy, so that the visitor may append to the log.
  struct Copy {
    LogPosition position;
    FrameId frame;
    std::string bytes, note;
  };
  std::vector<Copy> records;
  {
    std::lock_guard lock(mutex_);
    auto m = maps_.find(map_id);
    if (m == maps_.end()) return Status::Ok();
    for (auto it = m->second.records.lower_bound(from_position); it != m->second.records.end(); ++it) {
      const auto note = m->second.notes.find(it->first);
      records.push_back({it->first, it->second.first, it->second.second,
                         note == m->second.notes.end() ? std::string() : note->second});
    }
  }
  for (const Copy& r : records) {
    if (!visit(LogRecord{r.position, r.frame, r.bytes, r.note})) break;
  }
  return Status::Ok();
}

Status InMemoryScanLog::Release(std::string_view map_id, LogPosition upto_position) {
  std::lock_guard lock(mutex_);
  auto m = maps_.find(map_id);
  if (m == maps_.end()) return Status::Ok();
  MapLog& log = m->second;
  auto end = log.records.upper_bound(upto_position);
  for (auto it = log.records.begin(); it != end; ++it) {
    auto r = log.robots.find(it->second.first.robot_id);
    if (r != log.robots.end()) r->second.positions.erase(it->second.first.seq);
  }
  log.records.erase(log.records.begin(), end);
  log.notes.erase(log.notes.begin(), log.notes.upper_bound(upto_position));
  return Status::Ok();
}

Status InMemoryScanLog::PutNote(std::string_view map_id, LogPosition position, std::string_view note) {
  MAPSERVER_RETURN_IF_ERROR(ValidateNote(map_id, position));
  std::lock_guard lock(mutex_);
  auto m = maps_.find(map_id);
  if (m == maps_.end()) m = maps_.emplace(std::string(map_id), MapLog{}).first;
  m->second.notes[position] = std::string(note);
  return Status::Ok();
}

// ---------------------------------------------------------------------------------------------
// InMemoryMapStore

StatusOr<InMemoryMapStore::MapState*> InMemoryMapStore::FindLocked(std::string_view map_id) {
  MAPSERVER_RETURN_IF_ERROR(ValidateId("map_id", map_id));
  auto it = maps_.find(MapPrefix(map_id));
  if (it == maps_.end()) return NotFoundError("map '" + std::string(map_id) + "' not found");
  return &it->second;
}

Status InMemoryMapStore::CreateMap(const MapRecord& record) {
  MAPSERVER_RETURN_IF_ERROR(ValidateId("map_id", record.id));
  std::lock_guard lock(mutex_);
  auto [it, added] = maps_.try_emplace(MapPrefix(record.id));
  if (!added) return AlreadyExistsError("map '" + record.id + "' already exists");
  it->second.record = record;
  return Status::Ok();
}

Status InMemoryMapStore::UpdateMap(const MapRecord& record) {
  std::lock_guard lock(mutex_);
  StatusOr<MapState*> m = FindLocked(record.id);
  if (!m.ok()) return m.status();
  (*m)->record = record;
  return Status::Ok();
}

StatusOr<MapRecord> InMemoryMapStore::GetMap(std::string_view map_id) {
  std::lock_guard lock(mutex_);
  StatusOr<MapState*> m = FindLocked(map_id);
  if (!m.ok()) return m.status();
  return (*m)->record;
}

StatusOr<std::vector<MapRecord>> InMemoryMapStore::ListMaps() {
  std::lock_guard lock(mutex_);
  std::vector<MapRecord> out;
  for (const auto& [key, state] : maps_) out.push_back(state.record);
  return out;
}

Status InMemoryMapStore::DeleteMap(std::string_view map_id) {
  std::lock_guard lock(mutex_);
  MAPSERVER_RETURN_IF_ERROR(FindLocked(map_id).status());
  maps_.erase(MapPrefix(map_id));
  return Status::Ok();
}

StatusOr<MapCounters> InMemoryMapStore::GetCounters(std::string_view map_id) {
  std::lock_guard lock(mutex_);
  StatusOr<MapState*> m = FindLocked(map_id);
  if (!m.ok()) return m.status();
  return (*m)->counters;
}

StatusOr<std::optional<StoredBlock>> InMemoryMapStore::Get(std::string_view map_id, const BlockPos& pos) {
  MAPSERVER_RETURN_IF_ERROR(ValidateBlockPos(pos));
  std::lock_guard lock(mutex_);
  StatusOr<MapState*> m = FindLocked(map_id);
  if (!m.ok()) return m.status();
  auto it = (*m)->blocks.find(MortonOf(pos));
  if (it == (*m)->blocks.end()) return std::optional<StoredBlock>{};
  return std::optional<StoredBlock>{it->second};
}

StatusOr<std::vector<std::optional<StoredBlock>>> InMemoryMapStore::MultiGet(
    std::string_view map_id, std::span<const BlockPos> positions) {
  for (const BlockPos& p : positions) MAPSERVER_RETURN_IF_ERROR(ValidateBlockPos(p));
  std::lock_guard lock(mutex_);
  StatusOr<MapState*> m = FindLocked(map_id);
  if (!m.ok()) return m.status();
  std::vector<std::optional<StoredBlock>> out;
  out.reserve(positions.size());
  for (const BlockPos& p : positions) {
    auto it = (*m)->blocks.find(MortonOf(p));
    out.push_back(it == (*m)->blocks.end() ? std::nullopt : std::optional<StoredBlock>{it->second});
  }
  return out;
}

Status InMemoryMapStore::WriteLocked(MapState& m, std::span<const BlockWrite> writes,
                                     std::string_view map_id) {
  std::set<uint64_t> seen;
  for (const BlockWrite& w : writes) {
    MAPSERVER_RETURN_IF_ERROR(ValidateBlockPos(w.pos));
    const uint64_t code = MortonOf(w.pos);
    if (!seen.insert(code).second) {
      return InvalidArgumentError("map '" + std::string(map_id) + "': block " + ToString(w.pos) +
                                  " listed twice in one batch");
    }
    auto it = m.blocks.find(code);
    const std::optional<uint64_t> stored =
        it == m.blocks.end() ? std::nullopt : std::optional<uint64_t>{it->second.version};
    MAPSERVER_RETURN_IF_ERROR(CheckBlockWrite(map_id, w, stored));
  }
  for (const BlockWrite& w : writes) {
    const uint64_t code = MortonOf(w.pos);
    auto it = m.blocks.find(code);
    if (it != m.blocks.end()) m.by_version.erase({it->second.version, code});
    m.blocks[code] = StoredBlock{w.pos, w.version, w.applied, w.bytes};
    m.by_version[{w.version, code}] = true;
  }
  return Status::Ok();
}

Status InMemoryMapStore::Put(std::string_view map_id, const BlockWrite& write) {
  std::lock_guard lock(mutex_);
  StatusOr<MapState*> m = FindLocked(map_id);
  if (!m.ok()) return m.status();
  return WriteLocked(**m, std::span<const BlockWrite>(&write, 1), map_id);
}

Status InMemoryMapStore::PutBatch(std::string_view map_id, std::span<const BlockWrite> writes,
                                  const MapCounters& counters, std::span<const RobotCheckpoint> checkpoints) {
  std::lock_guard lock(mutex_);
  StatusOr<MapState*> m = FindLocked(map_id);
  if (!m.ok()) return m.status();
  MAPSERVER_RETURN_IF_ERROR(CheckCounters(map_id, counters, (*m)->counters));
  for (const RobotCheckpoint& c : checkpoints) MAPSERVER_RETURN_IF_ERROR(ValidateId("robot_id", c.robot_id));
  MAPSERVER_RETURN_IF_ERROR(WriteLocked(**m, writes, map_id));
  (*m)->counters = counters;
  for (const RobotCheckpoint& c : checkpoints) (*m)->checkpoints[c.robot_id] = c.bytes;
  return Status::Ok();
}

StatusOr<std::vector<RobotCheckpoint>> InMemoryMapStore::Checkpoints(std::string_view map_id) {
  std::lock_guard lock(mutex_);
  StatusOr<MapState*> m = FindLocked(map_id);
  if (!m.ok()) return m.status();
  std::vector<RobotCheckpoint> out;
  for (const auto& [robot, bytes] : (*m)->checkpoints) out.push_back({robot, bytes});
  return out;
}

Status InMemoryMapStore::ScanRegion(std::string_view map_id, const BlockBox& box, const BlockVisitor& visit) {
  MAPSERVER_RETURN_IF_ERROR(ValidateBlockBox(box));
  std::vector<StoredBlock> found;
  {
    std::lock_guard lock(mutex_);
    StatusOr<MapState*> m = FindLocked(map_id);
    if (!m.ok()) return m.status();
    const auto& blocks = (*m)->blocks;
    const uint64_t zmax = MortonOf(box.max);
    auto it = blocks.lower_bound(MortonOf(box.min));
    while (it != blocks.end() && it->first <= zmax) {
      if (box.Contains(it->second.pos)) {
        found.push_back(it->second);
        ++it;
        continue;
      }
      const std::optional<uint64_t> next = NextMortonInBox(it->first, box);
      if (!next) break;
      it = blocks.lower_bound(*next);
    }
  }
  for (const StoredBlock& b : found) {
    if (!visit(b)) break;
  }
  return Status::Ok();
}

Status InMemoryMapStore::Changes(std::string_view map_id, uint64_t since_version, const BlockVisitor& visit) {
  std::vector<StoredBlock> found;
  {
    std::lock_guard lock(mutex_);
    StatusOr<MapState*> m = FindLocked(map_id);
    if (!m.ok()) return m.status();
    const auto& index = (*m)->by_version;
    for (auto it = index.upper_bound({since_version, UINT64_MAX}); it != index.end(); ++it) {
      found.push_back((*m)->blocks.at(it->first.second));
    }
  }
  for (const StoredBlock& b : found) {
    if (!visit(b)) break;
  }
  return Status::Ok();
}

// ---------------------------------------------------------------------------------------------
// InMemoryRobotStore

Status InMemoryRobotStore::PutAll(std::span<const RobotRecord> records) {
  for (const RobotRecord& r : records) {
    MAPSERVER_RETURN_IF_ERROR(ValidateId("map_id", r.map_id));
    MAPSERVER_RETURN_IF_ERROR(ValidateId("robot_id", r.robot_id));
  }
  std::lock_guard lock(mutex_);
  for (const RobotRecord& r : records) robots_[{MapPrefix(r.map_id), MapPrefix(r.robot_id)}] = r;
  return Status::Ok();
}

Status InMemoryRobotStore::Delete(std::string_view map_id, std::string_view robot_id) {
  MAPSERVER_RETURN_IF_ERROR(ValidateId("map_id", map_id));
  MAPSERVER_RETURN_IF_ERROR(ValidateId("robot_id", robot_id));
  std::lock_guard lock(mutex_);
  robots_.erase({MapPrefix(map_id), MapPrefix(robot_id)});
  return Status::Ok();
}

StatusOr<std::vector<RobotRecord>> InMemoryRobotStore::List() {
  std::lock_guard lock(mutex_);
  std::vector<RobotRecord> out;
  out.reserve(robots_.size());
  for (const auto& [key, record] : robots_) out.push_back(record);
  return out;
}

}  // namespace mapserver::storage
