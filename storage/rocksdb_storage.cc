#include "storage/rocksdb_storage.h"

#include <rocksdb/db.h>
#include <rocksdb/cache.h>
#include <rocksdb/options.h>
#include <rocksdb/table.h>
#include <rocksdb/write_batch.h>

#include <atomic>
#include <condition_variable>
#include <deque>
#include <map>
#include <mutex>
#include <thread>
#include <unordered_map>
#include <unordered_set>
#include <vector>

#include "storage/ack_ledger.h"
#include "storage/keys.h"

namespace mapserver::storage {
namespace {

constexpr char kMetaMap = 'M';
constexpr char kMetaCounters = 'C';
constexpr char kMetaLastPosition = 'N';
constexpr char kMetaRobot = 'R';
// 'G' map prefix + robot id + BE64 first seq -> BE64 last seq: a range of seqs the robot skipped
// (never stored, and never storable: seqs increase), so that a late one is told so.
constexpr char kMetaGap = 'G';
// 'S' map prefix + robot id -> a robot checkpoint (RobotCheckpoint::bytes), written with the
// counters.
constexpr char kMetaCheckpoint = 'S';
// 'A' map prefix + robot id -> a registered robot (RobotRecord::value).
constexpr char kMetaRegisteredRobot = 'A';
// 'P' map prefix + BE64 position -> the note kept beside that log record (ScanLog::PutNote).
constexpr char kMetaNote = 'P';

// ---------------------------------------------------------------------------------------------
// The database and its column families.

class Db {
 public:
  ~Db() {
    for (rocksdb::ColumnFamilyHandle* h : handles_) (void)db_->DestroyColumnFamilyHandle(h);
    if (db_) (void)db_->Close();
  }

  static constexpr size_t kMemtableBytes = size_t{64} << 20;
  static constexpr size_t kBlockCacheBytes = size_t{32} << 20;

  Status Open(const std::string& dir, WalRecovery recovery) {
    dir_ = dir;
    rocksdb::DBOptions options;
    options.create_if_missing = true;
    options.create_missing_column_families = true;
    switch (recovery) {
      case WalRecovery::kPointInTime:
        options.wal_recovery_mode = rocksdb::WALRecoveryMode::kPointInTimeRecovery;
        break;
      case WalRecovery::kAbsoluteConsistency:
        options.wal_recovery_mode = rocksdb::WALRecoveryMode::kAbsoluteConsistency;
        break;
      case WalRecovery::kTolerateCorruptedTail:
        options.wal_recovery_mode = rocksdb::WALRecoveryMode::kTolerateCorruptedTailRecords;
        break;
    }
    // Bounded memory: all memtables together, and one block cache for every column family
    // (RocksDB's defaults give each of the six families up to 2 x 64 MB of memtables and a cache
    // of its own). What the database holds in memory is then at most about
    // kMemtableBytes + kBlockCacheBytes, on top of maps.memory_budget_bytes.
    options.db_write_buffer_size = kMemtableBytes;
    rocksdb::BlockBasedTableOptions table;
    table.block_cache = rocksdb::NewLRUCache(kBlockCacheBytes);
    rocksdb::ColumnFamilyOptions cf;
    cf.write_buffer_size = kMemtableBytes / 4;
    cf.table_factory.reset(rocksdb::NewBlockBasedTableFactory(table));
    // Logged frames (an HDL-64 frame: ~0.5 MB in the client's default point encoding, ~2 MB as
    // float32, at the sensor rate) live only until their blocks are flushed (seconds):
    // compressing them would cost CPU on the ingest path for bytes that are deleted soon after
    // (the robot compresses its points itself, common/point_codec.h).
    rocksdb::ColumnFamilyOptions log_cf = cf;
    log_cf.compression = rocksdb::kNoCompression;
    std::vector<rocksdb::ColumnFamilyDescriptor> families = {
        {rocksdb::kDefaultColumnFamilyName, cf}, {"log", log_cf}, {"log_index", cf},
        {"blocks", cf}, {"versions", cf}, {"meta", cf}};
    rocksdb::DB* raw = nullptr;
    MAPSERVER_RETURN_IF_ERROR(Map(rocksdb::DB::Open(options, dir, families, &handles_, &raw), "open"));
    db_.reset(raw);
    log = handles_[1];
    log_index = handles_[2];
    blocks = handles_[3];
    versions = handles_[4];
    meta = handles_[5];
    return Status::Ok();
  }

  // Our status for a RocksDB one, naming the operation and the folder.
  Status Map(const rocksdb::Status& s, std::string_view op) const {
    if (s.ok()) return Status::Ok();
    const std::string m = "rocksdb " + std::string(op) + " in '" + dir_ + "': " + s.ToString();
    if (s.IsNotFound()) return NotFoundError(m);
    if (s.IsCorruption()) return DataLossError(m);
    if (s.IsNoSpace()) return ResourceExhaustedError(m);
    if (s.IsInvalidArgument()) return InvalidArgumentError(m);
    if (s.IsNotSupported()) return UnimplementedError(m);
    if (s.IsIOError() || s.IsBusy() || s.IsTimedOut() || s.IsTryAgain() || s.IsAborted()) {
      return UnavailableError(m);
    }
    return InternalError(m);
  }

  // The value at `key`, nullopt when absent.
  StatusOr<std::optional<std::string>> Get(rocksdb::ColumnFamilyHandle* cf, const std::string& key,
                                           const rocksdb::Snapshot* snapshot = nullptr) const {
    rocksdb::ReadOptions ro;
    ro.snapshot = snapshot;
    std::string value;
    const rocksdb::Status s = db_->Get(ro, cf, key, &value);
    if (s.IsNotFound()) return std::optional<std::string>{};
    MAPSERVER_RETURN_IF_ERROR(Map(s, "get"));
    return std::optional<std::string>{std::move(value)};
  }

  Status Write(rocksdb::WriteBatch& batch, bool sync, std::string_view op) {
    rocksdb::WriteOptions wo;
    wo.sync = sync;
    return Map(db_->Write(wo, &batch), op);
  }

  rocksdb::DB& db() { return *db_; }
  rocksdb::ColumnFamilyHandle* log = nullptr;
  rocksdb::ColumnFamilyHandle* log_index = nullptr;
  rocksdb::ColumnFamilyHandle* blocks = nullptr;
  rocksdb::ColumnFamilyHandle* versions = nullptr;
  rocksdb::ColumnFamilyHandle* meta = nullptr;

 private:
  std::string dir_;
  std::unique_ptr<rocksdb::DB> db_;
  std::vector<rocksdb::ColumnFamilyHandle*> handles_;
};

bool StartsWith(const rocksdb::Slice& key, std::string_view prefix) {
  return key.size() >= prefix.size() && std::string_view(key.data(), prefix.size()) == prefix;
}

std::string MetaKey(char tag, std::string_view map_id) {
  std::string k(1, tag);
  AppendId(k, map_id);
  return k;
}
std::string RobotKey(std::string_view map_id, std::string_view robot_id) {
  std::string k = MetaKey(kMetaRobot, map_id);
  AppendId(k, robot_id);
  return k;
}
std::string GapKey(std::string_view map_id, std::string_view robot_id, uint64_t first_seq) {
  std::string k = MetaKey(kMetaGap, map_id);
  AppendId(k, robot_id);
  AppendBigEndian64(k, first_seq);
  return k;
}
std::string CheckpointKey(std::string_view map_id, std::string_view robot_id) {
  std::string k = MetaKey(kMetaCheckpoint, map_id);
  AppendId(k, robot_id);
  return k;
}
std::string NoteKey(std::string_view map_id, LogPosition position) {
  std::string k = MetaKey(kMetaNote, map_id);
  AppendBigEndian64(k, position);
  return k;
}
std::string LogKey(std::string_view map_id, LogPosition position) {
  std::string k = MapPrefix(map_id);
  AppendBigEndian64(k, position);
  return k;
}
std::string IndexKey(std::string_view map_id, std::string_view robot_id, uint64_t seq) {
  std::string k = MapPrefix(map_id);
  AppendId(k, robot_id);
  AppendBigEndian64(k, seq);
  return k;
}
// Puts key -> header + body into `batch` without first joining them (the batch copies the body
// once; a joined string would copy it twice).
rocksdb::Status PutHeaderAndBody(rocksdb::WriteBatch& batch, rocksdb::ColumnFamilyHandle* cf, const std::string& key,
                                 const std::string& header, std::string_view body) {
  const rocksdb::Slice key_part(key), value_parts[] = {rocksdb::Slice(header), rocksdb::Slice(body.data(), body.size())};
  return batch.Put(cf, rocksdb::SliceParts(&key_part, 1), rocksdb::SliceParts(value_parts, 2));
}

std::string BE64(uint64_t v) {
  std::string s;
  AppendBigEndian64(s, v);
  return s;
}

// A log record's value: robot id, BE64 seq, frame bytes.
struct LogValue {
  FrameId frame;
  std::string_view bytes;
};
std::optional<LogValue> ParseLogValue(std::string_view v) {
  if (v.empty()) return std::nullopt;
  const size_t n = static_cast<uint8_t>(v[0]);
  if (v.size() < 1 + n + 8) return std::nullopt;
  LogValue out;
  out.frame.robot_id = std::string(v.substr(1, n));
  out.frame.seq = *ReadBigEndian64(v, 1 + n);
  out.bytes = v.substr(1 + n + 8);
  return out;
}

Status CorruptRecord(std::string_view what, const rocksdb::Slice& key) {
  return DataLossError("rocksdb: malformed " + std::string(what) + " value under a key of " +
                       std::to_string(key.size()) + " bytes");
}

// ---------------------------------------------------------------------------------------------
// Scan log: one writer thread, group commit.

class RocksScanLog final : public ScanLog {
 public:
  RocksScanLog(Db& db, const RocksDbOptions& options, AckLedger* ledger)
      : db_(db), options_(options), ledger_(ledger) {
    writer_ = std::thread([this] { WriterLoop(); });
  }
  ~RocksScanLog() override {
    {
      std::lock_guard lock(queue_mutex_);
      stopping_ = true;
    }
    queue_cv_.notify_all();
    writer_.join();
  }

  void Append(std::string_view map_id, const FrameId& frame, std::string bytes, AppendDone done) override {
    const Status valid = ValidateAppend(map_id, frame);
    if (!valid.ok()) {
      done(valid);
      return;
    }
    {
      std::lock_guard lock(queue_mutex_);
      if (!stopping_) {
        queue_.push_back({std::string(map_id), frame, std::move(bytes), std::move(done)});
        queue_cv_.notify_one();
        return;
      }
    }
    done(UnavailableError("scan log: closing"));
  }

  StatusOr<std::optional<uint64_t>> LastFor(std::string_view map_id, std::string_view robot_id) override {
    MAPSERVER_RETURN_IF_ERROR(ValidateId("map_id", map_id));
    MAPSERVER_RETURN_IF_ERROR(ValidateId("robot_id", robot_id));
    StatusOr<std::optional<std::string>> v = db_.Get(db_.meta, RobotKey(map_id, robot_id));
    if (!v.ok()) return v.status();
    if (!v->has_value()) return std::optional<uint64_t>{};
    std::optional<uint64_t> seq = ReadBigEndian64(**v, 0);
    if (!seq) return DataLossError("rocksdb: malformed robot record of map '" + std::string(map_id) + "'");
    return seq;
  }

  StatusOr<LogPosition> LastPosition(std::string_view map_id) override {
    MAPSERVER_RETURN_IF_ERROR(ValidateId("map_id", map_id));
    StatusOr<std::optional<std::string>> v = db_.Get(db_.meta, MetaKey(kMetaLastPosition, map_id));
    if (!v.ok()) return v.status();
    if (!v->has_value()) return LogPosition{0};
    std::optional<uint64_t> p = ReadBigEndian64(**v, 0);
    if (!p) return DataLossError("rocksdb: malformed last position of map '" + std::string(map_id) + "'");
    return *p;
  }

  Status Replay(std::string_view map_id, LogPosition from_position, const RecordVisitor& visit) override {
    MAPSERVER_RETURN_IF_ERROR(ValidateId("map_id", map_id));
    const std::string prefix = MapPrefix(map_id);
    // The notes are walked beside the records: both are in position order.
    const std::string note_prefix = MetaKey(kMetaNote, map_id);
    std::unique_ptr<rocksdb::Iterator> notes(db_.db().NewIterator(rocksdb::ReadOptions(), db_.meta));
    notes->Seek(NoteKey(map_id, from_position));
    std::unique_ptr<rocksdb::Iterator> it(db_.db().NewIterator(rocksdb::ReadOptions(), db_.log));
    for (it->Seek(LogKey(map_id, from_position)); it->Valid() && StartsWith(it->key(), prefix); it->Next()) {
      const std::optional<uint64_t> position = ReadBigEndian64(it->key().ToStringView(), prefix.size());
      const std::optional<LogValue> v = ParseLogValue(it->value().ToStringView());
      if (!position || !v) return CorruptRecord("log", it->key());
      std::string_view note;
      for (; notes->Valid() && StartsWith(notes->key(), note_prefix); notes->Next()) {
        const std::optional<uint64_t> at = ReadBigEndian64(notes->key().ToStringView(), note_prefix.size());
        if (!at) return CorruptRecord("note", notes->key());
        if (*at < *position) continue;
        if (*at == *position) note = notes->value().ToStringView();
        break;
      }
      MAPSERVER_RETURN_IF_ERROR(db_.Map(notes->status(), "replay"));
      if (!visit(LogRecord{*position, v->frame, v->bytes, note})) return Status::Ok();
    }
    return db_.Map(it->status(), "replay");
  }

  Status Release(std::string_view map_id, LogPosition upto_position) override {
    MAPSERVER_RETURN_IF_ERROR(ValidateId("map_id", map_id));
    std::lock_guard lock(release_mutex_);
    const std::string prefix = MapPrefix(map_id);
    rocksdb::WriteBatch batch;
    std::unique_ptr<rocksdb::Iterator> it(db_.db().NewIterator(rocksdb::ReadOptions(), db_.log));
    for (it->Seek(prefix); it->Valid() && StartsWith(it->key(), prefix); it->Next()) {
      const std::optional<uint64_t> position = ReadBigEndian64(it->key().ToStringView(), prefix.size());
      if (!position) return CorruptRecord("log", it->key());
      if (*position > upto_position) break;
      const std::optional<LogValue> v = ParseLogValue(it->value().ToStringView());
      if (!v) return CorruptRecord("log", it->key());
      MAPSERVER_RETURN_IF_ERROR(db_.Map(batch.Delete(db_.log_index, IndexKey(map_id, v->frame.robot_id, v->frame.seq)), "release"));
    }
    MAPSERVER_RETURN_IF_ERROR(db_.Map(it->status(), "release"));
    const std::string end = upto_position == UINT64_MAX ? PrefixSuccessor(prefix) : LogKey(map_id, upto_position + 1);
    MAPSERVER_RETURN_IF_ERROR(db_.Map(batch.DeleteRange(db_.log, LogKey(map_id, 0), end), "release"));
    // The notes up to the position, where there are any (most maps have none: a range
    // tombstone per release would pile up in the meta family for nothing).
    const std::string note_prefix = MetaKey(kMetaNote, map_id);
    const std::string note_end = upto_position == UINT64_MAX ? PrefixSuccessor(note_prefix)
                                                             : NoteKey(map_id, upto_position + 1);
    std::unique_ptr<rocksdb::Iterator> notes(db_.db().NewIterator(rocksdb::ReadOptions(), db_.meta));
    notes->Seek(note_prefix);
    if (notes->Valid() && notes->key().compare(note_end) < 0) {
      MAPSERVER_RETURN_IF_ERROR(db_.Map(batch.DeleteRange(db_.meta, NoteKey(map_id, 0), note_end), "release"));
    }
    MAPSERVER_RETURN_IF_ERROR(db_.Map(notes->status(), "release"));
    return db_.Write(batch, /*sync=*/false, "release");
  }

  Status PutNote(std::string_view map_id, LogPosition position, std::string_view note) override {
    MAPSERVER_RETURN_IF_ERROR(ValidateNote(map_id, position));
    rocksdb::WriteBatch batch;
    MAPSERVER_RETURN_IF_ERROR(db_.Map(batch.Put(db_.meta, NoteKey(map_id, position), note), "put note"));
    return db_.Write(batch, /*sync=*/false, "put note");
  }
  bool KeepsNotes() const override { return true; }

  uint64_t writes() const { return writes_.load(); }

 private:
  struct Pending {
    std::string map_id;
    FrameId frame;
    std::string bytes;
    AppendDone done;
  };
  struct RobotState {
    uint64_t seq = 0;
    LogPosition position = 0;
  };
  // What one group commit changes; merged into the caches only when its write succeeded.
  struct Group {
    std::map<std::string, LogPosition> last_position;  // by map id
    std::map<std::pair<std::string, std::string>, RobotState> robots;
    std::map<std::string, LogPosition> index;  // IndexKey -> position, of this group's records
    std::map<std::string, uint64_t> gaps;      // GapKey -> last seq of the gap, of this group
  };

  // Whether `seq` of the robot lies in a range it skipped (this group's or a stored one).
  StatusOr<bool> InGap(const Pending& p, const Group& g) {
    const std::string key = GapKey(p.map_id, p.frame.robot_id, p.frame.seq);
    const std::string prefix = key.substr(0, key.size() - 8);
    for (const auto& [gap_key, last] : g.gaps) {
      if (gap_key.compare(0, prefix.size(), prefix) == 0 && gap_key <= key && p.frame.seq <= last) return true;
    }
    std::unique_ptr<rocksdb::Iterator> it(db_.db().NewIterator(rocksdb::ReadOptions(), db_.meta));
    it->SeekForPrev(key);
    MAPSERVER_RETURN_IF_ERROR(db_.Map(it->status(), "gap lookup"));
    if (!it->Valid() || !StartsWith(it->key(), prefix)) return false;
    const std::optional<uint64_t> last = ReadBigEndian64(it->value().ToStringView(), 0);
    if (!last) return DataLossError("rocksdb: malformed gap record of map '" + p.map_id + "'");
    return p.frame.seq <= *last;
  }

  void WriterLoop() {
    for (;;) {
      std::vector<Pending> group;
      {
        std::unique_lock lock(queue_mutex_);
        queue_cv_.wait(lock, [this] { return stopping_ || !queue_.empty(); });
        if (queue_.empty()) return;  // stopping, and everything queued is done
        size_t bytes = 0;
        while (!queue_.empty() && group.size() < options_.max_batch_records &&
               (group.empty() || bytes + queue_.front().bytes.size() <= options_.max_batch_bytes)) {
          bytes += queue_.front().bytes.size();
          group.push_back(std::move(queue_.front()));
          queue_.pop_front();
        }
      }
      CommitGroup(group);
    }
  }

  StatusOr<LogPosition> LastPositionOf(const std::string& map_id, Group& g) {
    if (auto it = g.last_position.find(map_id); it != g.last_position.end()) return it->second;
    if (auto it = last_position_.find(map_id); it != last_position_.end()) return it->second;
    StatusOr<LogPosition> p = LastPosition(map_id);
    if (p.ok()) last_position_[map_id] = *p;
    return p;
  }

  StatusOr<RobotState> RobotOf(const std::string& map_id, const std::string& robot_id, Group& g) {
    const auto key = std::make_pair(map_id, robot_id);
    if (auto it = g.robots.find(key); it != g.robots.end()) return it->second;
    if (auto it = robots_.find(key); it != robots_.end()) return it->second;
    StatusOr<std::optional<std::string>> v = db_.Get(db_.meta, RobotKey(map_id, robot_id));
    if (!v.ok()) return v.status();
    RobotState r;
    if (v->has_value()) {
      const std::optional<uint64_t> seq = ReadBigEndian64(**v, 0), pos = ReadBigEndian64(**v, 8);
      if (!seq || !pos) return DataLossError("rocksdb: malformed robot record of map '" + map_id + "'");
      r = {*seq, *pos};
    }
    robots_[key] = r;
    return r;
  }

  // The position of an already durable frame (0 when it was released or never stored).
  StatusOr<LogPosition> OriginalPosition(const Pending& p, Group& g, bool& in_group) {
    const std::string key = IndexKey(p.map_id, p.frame.robot_id, p.frame.seq);
    if (auto it = g.index.find(key); it != g.index.end()) {
      in_group = true;
      return it->second;
    }
    StatusOr<std::optional<std::string>> v = db_.Get(db_.log_index, key);
    if (!v.ok()) return v.status();
    if (!v->has_value()) return LogPosition{0};
    const std::optional<uint64_t> pos = ReadBigEndian64(**v, 0);
    if (!pos) return DataLossError("rocksdb: malformed log index entry of map '" + p.map_id + "'");
    return *pos;
  }

  void CommitGroup(std::vector<Pending>& group) {
    Group g;
    // Room for the frames up front: the batch's buffer grown by doubling would copy every frame
    // again for each frame added.
    size_t frame_bytes = 0;
    for (const Pending& p : group) frame_bytes += p.bytes.size() + 256;
    rocksdb::WriteBatch batch(frame_bytes + 1024);
    std::vector<std::optional<StatusOr<AppendResult>>> results(group.size());
    std::vector<bool> needs_write(group.size(), false);
    for (size_t i = 0; i < group.size(); ++i) {
      const Pending& p = group[i];
      StatusOr<RobotState> robot = RobotOf(p.map_id, p.frame.robot_id, g);
      if (!robot.ok()) {
        results[i] = robot.status();
        continue;
      }
      if (p.frame.seq <= robot->seq) {
        bool in_group = false;
        StatusOr<LogPosition> original = OriginalPosition(p, g, in_group);
        if (!original.ok()) {
          results[i] = original.status();
          continue;
        }
        if (*original == 0) {
          // Not held: released after its flush (a duplicate), or never stored (skipped).
          StatusOr<bool> skipped = InGap(p, g);
          if (!skipped.ok()) {
            results[i] = skipped.status();
            continue;
          }
          if (*skipped) {
            results[i] = InvalidArgumentError(SkippedSeqMessage(p.frame.seq, robot->seq));
            continue;
          }
        }
        results[i] = AppendResult{*original, true};
        needs_write[i] = in_group;  // acknowledged only if the original's write succeeds
        continue;
      }
      StatusOr<LogPosition> last = LastPositionOf(p.map_id, g);
      if (!last.ok()) {
        results[i] = last.status();
        continue;
      }
      const LogPosition position = *last + 1;
      // The value is the frame's id and its bytes.
      std::string header;
      AppendId(header, p.frame.robot_id);
      AppendBigEndian64(header, p.frame.seq);
      const std::string index_key = IndexKey(p.map_id, p.frame.robot_id, p.frame.seq);
      Status s = db_.Map(PutHeaderAndBody(batch, db_.log, LogKey(p.map_id, position), header, p.bytes), "append");
      if (s.ok()) s = db_.Map(batch.Put(db_.log_index, index_key, BE64(position)), "append");
      if (!s.ok()) {
        results[i] = s;
        continue;
      }
      if (p.frame.seq > robot->seq + 1) {
        const std::string gap_key = GapKey(p.map_id, p.frame.robot_id, robot->seq + 1);
        Status gap = db_.Map(batch.Put(db_.meta, gap_key, BE64(p.frame.seq - 1)), "append");
        if (!gap.ok()) {
          results[i] = gap;
          continue;
        }
        g.gaps[gap_key] = p.frame.seq - 1;
      }
      g.last_position[p.map_id] = position;
      g.robots[{p.map_id, p.frame.robot_id}] = {p.frame.seq, position};
      g.index[index_key] = position;
      results[i] = AppendResult{position, false};
      needs_write[i] = true;
    }
    Status written = Status::Ok();
    if (!g.index.empty()) {
      for (const auto& [map_id, position] : g.last_position) {
        if (written.ok()) written = db_.Map(batch.Put(db_.meta, MetaKey(kMetaLastPosition, map_id), BE64(position)), "append");
      }
      for (const auto& [key, r] : g.robots) {
        if (written.ok()) written = db_.Map(batch.Put(db_.meta, RobotKey(key.first, key.second), BE64(r.seq) + BE64(r.position)), "append");
      }
      if (written.ok()) written = db_.Write(batch, options_.sync, "append");
      writes_.fetch_add(1);
      // The ledger witnesses what is acknowledged, apart from the database's own log.
      if (written.ok() && ledger_ != nullptr) {
        std::vector<AckLedger::Entry> entries;
        entries.reserve(g.robots.size());
        for (const auto& [key, r] : g.robots) entries.push_back({key.first, key.second, r.seq});
        written = ledger_->Record(entries);
      }
    }
    if (written.ok()) {
      for (auto& [map_id, position] : g.last_position) last_position_[map_id] = position;
      for (auto& [key, r] : g.robots) robots_[key] = r;
    } else {
      // Nothing of the group is stored; forget what was read too, in case the DB changed.
      last_position_.clear();
      robots_.clear();
    }
    for (size_t i = 0; i < group.size(); ++i) {
      if (needs_write[i] && !written.ok()) {
        group[i].done(written);
      } else {
        group[i].done(std::move(*results[i]));
      }
    }
  }

  Db& db_;
  const RocksDbOptions options_;
  AckLedger* const ledger_;  // may be null
  std::mutex queue_mutex_;
  std::condition_variable queue_cv_;
  std::deque<Pending> queue_;  // guarded by queue_mutex_
  bool stopping_ = false;      // guarded by queue_mutex_
  std::mutex release_mutex_;
  std::atomic<uint64_t> writes_{0};
  // Writer thread only: what the log holds, as of the last successful group.
  std::map<std::string, LogPosition> last_position_;
  std::map<std::pair<std::string, std::string>, RobotState> robots_;
  std::thread writer_;  // last: started after everything it uses
};

// ---------------------------------------------------------------------------------------------
// Map store.

std::string EncodeRecord(const MapRecord& r) {
  std::string v;
  AppendBigEndian64(v, r.name.size());
  v += r.name;
  v += r.metadata;
  return v;
}
std::optional<MapRecord> DecodeRecord(std::string_view id, std::string_view v) {
  const std::optional<uint64_t> n = ReadBigEndian64(v, 0);
  if (!n || *n > v.size() - 8) return std::nullopt;
  return MapRecord{std::string(id), std::string(v.substr(8, *n)), std::string(v.substr(8 + *n))};
}
std::string EncodeCounters(const MapCounters& c) { return BE64(c.scans) + BE64(c.version) + BE64(c.applied); }
std::optional<MapCounters> DecodeCounters(std::string_view v) {
  const auto s = ReadBigEndian64(v, 0), ver = ReadBigEndian64(v, 8), a = ReadBigEndian64(v, 16);
  if (!s || !ver || !a || *s > UINT32_MAX) return std::nullopt;
  return MapCounters{static_cast<uint32_t>(*s), *ver, *a};
}

std::string BlockKeyOf(std::string_view map_id, uint64_t morton) {
  std::string k = MapPrefix(map_id);
  AppendBigEndian64(k, morton);
  return k;
}
std::string VersionKey(std::string_view map_id, uint64_t version, uint64_t morton) {
  std::string k = MapPrefix(map_id);
  AppendBigEndian64(k, version);
  AppendBigEndian64(k, morton);
  return k;
}
// A stored block is BE64(version) BE64(applied) and the encoded block (PutHeaderAndBody).
std::string BlockValueHeader(const BlockWrite& w) { return BE64(w.version) + BE64(w.applied); }
std::optional<StoredBlock> DecodeBlockValue(uint64_t morton, std::string_view v) {
  const auto version = ReadBigEndian64(v, 0), applied = ReadBigEndian64(v, 8);
  if (!version || !applied) return std::nullopt;
  return StoredBlock{PosOfMorton(morton), *version, *applied, std::string(v.substr(16))};
}

class RocksMapStore final : public MapStore {
 public:
  explicit RocksMapStore(Db& db) : db_(db) {}

  Status CreateMap(const MapRecord& record) override {
    MAPSERVER_RETURN_IF_ERROR(ValidateId("map_id", record.id));
    std::lock_guard lock(write_mutex_);
    StatusOr<std::optional<std::string>> existing = db_.Get(db_.meta, MetaKey(kMetaMap, record.id));
    if (!existing.ok()) return existing.status();
    if (existing->has_value()) return AlreadyExistsError("map '" + record.id + "' already exists");
    rocksdb::WriteBatch batch;
    MAPSERVER_RETURN_IF_ERROR(db_.Map(batch.Put(db_.meta, MetaKey(kMetaMap, record.id), EncodeRecord(record)), "create map"));
    MAPSERVER_RETURN_IF_ERROR(db_.Map(batch.Put(db_.meta, MetaKey(kMetaCounters, record.id), EncodeCounters({})), "create map"));
    return db_.Write(batch, true, "create map");
  }

  Status UpdateMap(const MapRecord& record) override {
    std::lock_guard lock(write_mutex_);
    MAPSERVER_RETURN_IF_ERROR(CheckMap(record.id));
    rocksdb::WriteBatch batch;
    MAPSERVER_RETURN_IF_ERROR(db_.Map(batch.Put(db_.meta, MetaKey(kMetaMap, record.id), EncodeRecord(record)), "update map"));
    return db_.Write(batch, true, "update map");
  }

  StatusOr<MapRecord> GetMap(std::string_view map_id) override {
    MAPSERVER_RETURN_IF_ERROR(ValidateId("map_id", map_id));
    StatusOr<std::optional<std::string>> v = db_.Get(db_.meta, MetaKey(kMetaMap, map_id));
    if (!v.ok()) return v.status();
    if (!v->has_value()) return NotFoundError("map '" + std::string(map_id) + "' not found");
    std::optional<MapRecord> r = DecodeRecord(map_id, **v);
    if (!r) return DataLossError("rocksdb: malformed record of map '" + std::string(map_id) + "'");
    return *r;
  }

  StatusOr<std::vector<MapRecord>> ListMaps() override {
    std::vector<MapRecord> out;
    const std::string prefix(1, kMetaMap);
    std::unique_ptr<rocksdb::Iterator> it(db_.db().NewIterator(rocksdb::ReadOptions(), db_.meta));
    for (it->Seek(prefix); it->Valid() && StartsWith(it->key(), prefix); it->Next()) {
      const std::string_view key = it->key().ToStringView();
      if (key.size() < 2 || key.size() != size_t{2} + static_cast<uint8_t>(key[1])) return CorruptRecord("map key", it->key());
      std::optional<MapRecord> r = DecodeRecord(key.substr(2), it->value().ToStringView());
      if (!r) return CorruptRecord("map record", it->key());
      out.push_back(std::move(*r));
    }
    MAPSERVER_RETURN_IF_ERROR(db_.Map(it->status(), "list maps"));
    return out;
  }

  Status DeleteMap(std::string_view map_id) override {
    std::lock_guard lock(write_mutex_);
    MAPSERVER_RETURN_IF_ERROR(CheckMap(map_id));
    const std::string prefix = MapPrefix(map_id), end = PrefixSuccessor(prefix);
    rocksdb::WriteBatch batch;
    MAPSERVER_RETURN_IF_ERROR(db_.Map(batch.DeleteRange(db_.blocks, prefix, end), "delete map"));
    MAPSERVER_RETURN_IF_ERROR(db_.Map(batch.DeleteRange(db_.versions, prefix, end), "delete map"));
    MAPSERVER_RETURN_IF_ERROR(db_.Map(batch.Delete(db_.meta, MetaKey(kMetaMap, map_id)), "delete map"));
    MAPSERVER_RETURN_IF_ERROR(db_.Map(batch.Delete(db_.meta, MetaKey(kMetaCounters, map_id)), "delete map"));
    const std::string checkpoints = MetaKey(kMetaCheckpoint, map_id);
    MAPSERVER_RETURN_IF_ERROR(db_.Map(batch.DeleteRange(db_.meta, checkpoints, PrefixSuccessor(checkpoints)), "delete map"));
    const std::string notes = MetaKey(kMetaNote, map_id);
    MAPSERVER_RETURN_IF_ERROR(db_.Map(batch.DeleteRange(db_.meta, notes, PrefixSuccessor(notes)), "delete map"));
    stored_versions_.erase(std::string(map_id));
    return db_.Write(batch, true, "delete map");
  }

  StatusOr<MapCounters> GetCounters(std::string_view map_id) override {
    MAPSERVER_RETURN_IF_ERROR(CheckMap(map_id));
    return ReadCounters(map_id);
  }

  StatusOr<std::vector<RobotCheckpoint>> Checkpoints(std::string_view map_id) override {
    MAPSERVER_RETURN_IF_ERROR(CheckMap(map_id));
    const std::string prefix = MetaKey(kMetaCheckpoint, map_id);
    std::vector<RobotCheckpoint> out;
    std::unique_ptr<rocksdb::Iterator> it(db_.db().NewIterator(rocksdb::ReadOptions(), db_.meta));
    for (it->Seek(prefix); it->Valid() && StartsWith(it->key(), prefix); it->Next()) {
      const std::string_view key = it->key().ToStringView();
      if (key.size() < prefix.size() + 2 || key.size() != prefix.size() + 1 + static_cast<uint8_t>(key[prefix.size()])) {
        return CorruptRecord("checkpoint key", it->key());
      }
      out.push_back({std::string(key.substr(prefix.size() + 1)), it->value().ToString()});
    }
    MAPSERVER_RETURN_IF_ERROR(db_.Map(it->status(), "checkpoints"));
    return out;
  }

  StatusOr<std::optional<StoredBlock>> Get(std::string_view map_id, const BlockPos& pos) override {
    MAPSERVER_RETURN_IF_ERROR(ValidateBlockPos(pos));
    MAPSERVER_RETURN_IF_ERROR(CheckMap(map_id));
    return ReadBlock(map_id, MortonOf(pos), nullptr);
  }

  StatusOr<std::vector<std::optional<StoredBlock>>> MultiGet(std::string_view map_id,
                                                             std::span<const BlockPos> positions) override {
    for (const BlockPos& p : positions) MAPSERVER_RETURN_IF_ERROR(ValidateBlockPos(p));
    MAPSERVER_RETURN_IF_ERROR(CheckMap(map_id));
    std::vector<std::string> keys;
    keys.reserve(positions.size());
    for (const BlockPos& p : positions) keys.push_back(BlockKeyOf(map_id, MortonOf(p)));
    std::vector<rocksdb::Slice> slices(keys.begin(), keys.end());
    std::vector<rocksdb::ColumnFamilyHandle*> families(keys.size(), db_.blocks);
    std::vector<std::string> values;
    const std::vector<rocksdb::Status> statuses =
        db_.db().MultiGet(rocksdb::ReadOptions(), families, slices, &values);
    std::vector<std::optional<StoredBlock>> out(positions.size());
    for (size_t i = 0; i < positions.size(); ++i) {
      if (statuses[i].IsNotFound()) continue;
      MAPSERVER_RETURN_IF_ERROR(db_.Map(statuses[i], "multiget"));
      out[i] = DecodeBlockValue(MortonOf(positions[i]), values[i]);
      if (!out[i]) return DataLossError("rocksdb: malformed block " + ToString(positions[i]) + " of map '" + std::string(map_id) + "'");
    }
    return out;
  }

  Status Put(std::string_view map_id, const BlockWrite& write) override {
    std::lock_guard lock(write_mutex_);
    MAPSERVER_RETURN_IF_ERROR(CheckMap(map_id));
    const std::span<const BlockWrite> writes(&write, 1);
    MAPSERVER_RETURN_IF_ERROR(CheckWrites(map_id, writes));
    rocksdb::WriteBatch batch;
    MAPSERVER_RETURN_IF_ERROR(AddWrites(map_id, writes, batch));
    return WriteAndRemember(map_id, batch, writes, true, "put block");
  }

  Status PutBatch(std::string_view map_id, std::span<const BlockWrite> writes, const MapCounters& counters,
                  std::span<const RobotCheckpoint> checkpoints) override {
    std::lock_guard lock(write_mutex_);
    MAPSERVER_RETURN_IF_ERROR(CheckMap(map_id));
    StatusOr<MapCounters> stored = ReadCounters(map_id);
    if (!stored.ok()) return stored.status();
    MAPSERVER_RETURN_IF_ERROR(CheckCounters(map_id, counters, *stored));
    MAPSERVER_RETURN_IF_ERROR(CheckWrites(map_id, writes));
    for (const RobotCheckpoint& c : checkpoints) MAPSERVER_RETURN_IF_ERROR(ValidateId("robot_id", c.robot_id));
    // The blocks go in chunks of about kChunkBytes, not synced, and the counters with the last
    // chunk, synced (which makes every earlier chunk durable too): a flush of tens of megabytes
    // in one write would hold up the scan log's appends (the robots' acks) behind it.
    size_t begin = 0;
    while (true) {
      size_t end = begin, bytes = 0;
      while (end < writes.size() && (end == begin || bytes + writes[end].bytes.size() <= kChunkBytes)) {
        bytes += writes[end].bytes.size();
        ++end;
      }
      const bool last = end == writes.size();
      const std::span<const BlockWrite> chunk = writes.subspan(begin, end - begin);
      rocksdb::WriteBatch batch(bytes + 128 * chunk.size() + 1024);  // no regrowth copies
      MAPSERVER_RETURN_IF_ERROR(AddWrites(map_id, chunk, batch));
      if (last) {
        // The checkpoints belong to the counters' applied position: the same synced write.
        for (const RobotCheckpoint& c : checkpoints) {
          MAPSERVER_RETURN_IF_ERROR(db_.Map(batch.Put(db_.meta, CheckpointKey(map_id, c.robot_id), c.bytes), "put batch"));
        }
        MAPSERVER_RETURN_IF_ERROR(db_.Map(batch.Put(db_.meta, MetaKey(kMetaCounters, map_id), EncodeCounters(counters)), "put batch"));
      }
      MAPSERVER_RETURN_IF_ERROR(WriteAndRemember(map_id, batch, chunk, last, "put batch"));
      if (last) return Status::Ok();
      begin = end;
    }
  }

  Status ScanRegion(std::string_view map_id, const BlockBox& box, const BlockVisitor& visit) override {
    MAPSERVER_RETURN_IF_ERROR(ValidateBlockBox(box));
    MAPSERVER_RETURN_IF_ERROR(CheckMap(map_id));
    const std::string prefix = MapPrefix(map_id);
    const uint64_t zmax = MortonOf(box.max);
    std::unique_ptr<rocksdb::Iterator> it(db_.db().NewIterator(rocksdb::ReadOptions(), db_.blocks));
    it->Seek(BlockKeyOf(map_id, MortonOf(box.min)));
    while (it->Valid() && StartsWith(it->key(), prefix)) {
      const std::optional<uint64_t> code = ReadBigEndian64(it->key().ToStringView(), prefix.size());
      if (!code) return CorruptRecord("block key", it->key());
      if (*code > zmax) break;
      const BlockPos pos = PosOfMorton(*code);
      if (!box.Contains(pos)) {
        const std::optional<uint64_t> next = NextMortonInBox(*code, box);
        if (!next) break;
        it->Seek(BlockKeyOf(map_id, *next));
        continue;
      }
      std::optional<StoredBlock> b = DecodeBlockValue(*code, it->value().ToStringView());
      if (!b) return CorruptRecord("block", it->key());
      if (!visit(*b)) return Status::Ok();
      it->Next();
    }
    return db_.Map(it->status(), "scan region");
  }

  Status Changes(std::string_view map_id, uint64_t since_version, const BlockVisitor& visit) override {
    MAPSERVER_RETURN_IF_ERROR(CheckMap(map_id));
    if (since_version == UINT64_MAX) return Status::Ok();
    const std::string prefix = MapPrefix(map_id);
    const rocksdb::Snapshot* snapshot = db_.db().GetSnapshot();
    struct Release {
      rocksdb::DB& db;
      const rocksdb::Snapshot* s;
      ~Release() { db.ReleaseSnapshot(s); }
    } release{db_.db(), snapshot};
    rocksdb::ReadOptions ro;
    ro.snapshot = snapshot;
    std::unique_ptr<rocksdb::Iterator> it(db_.db().NewIterator(ro, db_.versions));
    std::string start = prefix;
    AppendBigEndian64(start, since_version + 1);
    for (it->Seek(start); it->Valid() && StartsWith(it->key(), prefix); it->Next()) {
      const std::optional<uint64_t> code = ReadBigEndian64(it->key().ToStringView(), prefix.size() + 8);
      if (!code) return CorruptRecord("version key", it->key());
      StatusOr<std::optional<StoredBlock>> b = ReadBlock(map_id, *code, snapshot);
      if (!b.ok()) return b.status();
      if (!b->has_value()) return DataLossError("rocksdb: version index of map '" + std::string(map_id) + "' names a missing block " + ToString(PosOfMorton(*code)));
      if (!visit(**b)) return Status::Ok();
    }
    return db_.Map(it->status(), "changes");
  }

 private:
  Status CheckMap(std::string_view map_id) {
    MAPSERVER_RETURN_IF_ERROR(ValidateId("map_id", map_id));
    StatusOr<std::optional<std::string>> v = db_.Get(db_.meta, MetaKey(kMetaMap, map_id));
    if (!v.ok()) return v.status();
    if (!v->has_value()) return NotFoundError("map '" + std::string(map_id) + "' not found");
    return Status::Ok();
  }

  StatusOr<MapCounters> ReadCounters(std::string_view map_id) {
    StatusOr<std::optional<std::string>> v = db_.Get(db_.meta, MetaKey(kMetaCounters, map_id));
    if (!v.ok()) return v.status();
    if (!v->has_value()) return MapCounters{};
    std::optional<MapCounters> c = DecodeCounters(**v);
    if (!c) return DataLossError("rocksdb: malformed counters of map '" + std::string(map_id) + "'");
    return *c;
  }

  StatusOr<std::optional<StoredBlock>> ReadBlock(std::string_view map_id, uint64_t morton,
                                                 const rocksdb::Snapshot* snapshot) {
    StatusOr<std::optional<std::string>> v = db_.Get(db_.blocks, BlockKeyOf(map_id, morton), snapshot);
    if (!v.ok()) return v.status();
    if (!v->has_value()) return std::optional<StoredBlock>{};
    std::optional<StoredBlock> b = DecodeBlockValue(morton, **v);
    if (!b) return DataLossError("rocksdb: malformed block " + ToString(PosOfMorton(morton)) + " of map '" + std::string(map_id) + "'");
    return b;
  }

  // The stored version of a block (nullopt: never stored), from the cache of what this store
  // wrote or read, else from the block's value header. Needs write_mutex_.
  StatusOr<std::optional<uint64_t>> StoredVersion(std::string_view map_id, uint64_t morton) {
    auto& known = stored_versions_[std::string(map_id)];
    if (auto it = known.find(morton); it != known.end()) {
      return it->second == kNeverStored ? std::optional<uint64_t>{} : std::optional<uint64_t>{it->second};
    }
    rocksdb::PinnableSlice value;
    const rocksdb::Status s = db_.db().Get(rocksdb::ReadOptions(), db_.blocks, BlockKeyOf(map_id, morton), &value);
    if (s.IsNotFound()) {
      known[morton] = kNeverStored;
      return std::optional<uint64_t>{};
    }
    MAPSERVER_RETURN_IF_ERROR(db_.Map(s, "get block version"));
    const std::optional<uint64_t> version = ReadBigEndian64(value.ToStringView(), 0);
    if (!version) return DataLossError("rocksdb: malformed block " + ToString(PosOfMorton(morton)) + " of map '" + std::string(map_id) + "'");
    known[morton] = *version;
    return std::optional<uint64_t>{*version};
  }

  // Checks every write of one Put / PutBatch before anything is written: each block once, each
  // CAS against the stored version. Needs write_mutex_.
  Status CheckWrites(std::string_view map_id, std::span<const BlockWrite> writes) {
    std::unordered_set<uint64_t> seen;
    seen.reserve(writes.size());
    for (const BlockWrite& w : writes) {
      MAPSERVER_RETURN_IF_ERROR(ValidateBlockPos(w.pos));
      const uint64_t code = MortonOf(w.pos);
      if (!seen.insert(code).second) {
        return InvalidArgumentError("map '" + std::string(map_id) + "': block " + ToString(w.pos) + " listed twice in one batch");
      }
      StatusOr<std::optional<uint64_t>> stored = StoredVersion(map_id, code);
      if (!stored.ok()) return stored.status();
      MAPSERVER_RETURN_IF_ERROR(CheckBlockWrite(map_id, w, *stored));
    }
    return Status::Ok();
  }

  // Adds checked writes to `batch` (the block, its version index entry, the old entry removed).
  // Needs write_mutex_.
  Status AddWrites(std::string_view map_id, std::span<const BlockWrite> writes, rocksdb::WriteBatch& batch) {
    for (const BlockWrite& w : writes) {
      const uint64_t code = MortonOf(w.pos);
      StatusOr<std::optional<uint64_t>> stored = StoredVersion(map_id, code);
      if (!stored.ok()) return stored.status();
      if (*stored) MAPSERVER_RETURN_IF_ERROR(db_.Map(batch.Delete(db_.versions, VersionKey(map_id, **stored, code)), "put block"));
      MAPSERVER_RETURN_IF_ERROR(db_.Map(PutHeaderAndBody(batch, db_.blocks, BlockKeyOf(map_id, code), BlockValueHeader(w), w.bytes), "put block"));
      MAPSERVER_RETURN_IF_ERROR(db_.Map(batch.Put(db_.versions, VersionKey(map_id, w.version, code), ""), "put block"));
    }
    return Status::Ok();
  }

  // Writes `batch` and, once written, remembers the versions of `writes`; on failure forgets what
  // it knew of the map (the next check reads the stored versions again). Needs write_mutex_.
  Status WriteAndRemember(std::string_view map_id, rocksdb::WriteBatch& batch, std::span<const BlockWrite> writes,
                          bool sync, std::string_view op) {
    const Status written = db_.Write(batch, sync, op);
    if (!written.ok()) {
      stored_versions_.erase(std::string(map_id));
      return written;
    }
    auto& known = stored_versions_[std::string(map_id)];
    for (const BlockWrite& w : writes) known[MortonOf(w.pos)] = w.version;
    return Status::Ok();
  }

  static constexpr size_t kChunkBytes = size_t{4} << 20;
  static constexpr uint64_t kNeverStored = UINT64_MAX;

  Db& db_;
  std::mutex write_mutex_;  // serialises writes: CAS checks and their batches are one step
  // Per map, per block (Morton code): its stored version, or kNeverStored. This store is the
  // only writer of its database, so the cache stays exact; guarded by write_mutex_.
  std::unordered_map<std::string, std::unordered_map<uint64_t, uint64_t>> stored_versions_;
};

// ---------------------------------------------------------------------------------------------
// Robot store: records in the meta column family, synced.

class RocksRobotStore final : public RobotStore {
 public:
  explicit RocksRobotStore(Db& db) : db_(db) {}

  Status PutAll(std::span<const RobotRecord> records) override {
    rocksdb::WriteBatch batch;
    for (const RobotRecord& r : records) {
      MAPSERVER_RETURN_IF_ERROR(ValidateId("map_id", r.map_id));
      MAPSERVER_RETURN_IF_ERROR(ValidateId("robot_id", r.robot_id));
      MAPSERVER_RETURN_IF_ERROR(db_.Map(batch.Put(db_.meta, KeyOf(r.map_id, r.robot_id), r.value), "put robot"));
    }
    if (records.empty()) return Status::Ok();
    return db_.Write(batch, true, "put robot");
  }

  Status Delete(std::string_view map_id, std::string_view robot_id) override {
    MAPSERVER_RETURN_IF_ERROR(ValidateId("map_id", map_id));
    MAPSERVER_RETURN_IF_ERROR(ValidateId("robot_id", robot_id));
    rocksdb::WriteBatch batch;
    MAPSERVER_RETURN_IF_ERROR(db_.Map(batch.Delete(db_.meta, KeyOf(map_id, robot_id)), "delete robot"));
    return db_.Write(batch, true, "delete robot");
  }

  StatusOr<std::vector<RobotRecord>> List() override {
    const std::string prefix(1, kMetaRegisteredRobot);
    std::vector<RobotRecord> out;
    std::unique_ptr<rocksdb::Iterator> it(db_.db().NewIterator(rocksdb::ReadOptions(), db_.meta));
    for (it->Seek(prefix); it->Valid() && StartsWith(it->key(), prefix); it->Next()) {
      // 'A', map id length, map id, robot id length, robot id.
      const std::string_view key = it->key().ToStringView();
      if (key.size() < 2) return CorruptRecord("robot key", it->key());
      const size_t map_size = static_cast<uint8_t>(key[1]);
      if (key.size() < 3 + map_size || key.size() != 3 + map_size + static_cast<uint8_t>(key[2 + map_size])) {
        return CorruptRecord("robot key", it->key());
      }
      out.push_back({std::string(key.substr(2, map_size)), std::string(key.substr(3 + map_size)), it->value().ToString()});
    }
    MAPSERVER_RETURN_IF_ERROR(db_.Map(it->status(), "list robots"));
    return out;
  }

 private:
  static std::string KeyOf(std::string_view map_id, std::string_view robot_id) {
    std::string k = MetaKey(kMetaRegisteredRobot, map_id);
    AppendId(k, robot_id);
    return k;
  }

  Db& db_;
};

}  // namespace

struct RocksDbStorage::Impl {
  std::unique_ptr<AckLedger> ledger;  // outlives the log, which records into it
  Db db;
  std::unique_ptr<RocksScanLog> log;
  std::unique_ptr<RocksMapStore> store;
  std::unique_ptr<RocksRobotStore> robots;
  ~Impl() {
    log.reset();  // finishes queued appends while the database is open
    store.reset();
    robots.reset();
  }
};

RocksDbStorage::RocksDbStorage(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
RocksDbStorage::~RocksDbStorage() = default;

StatusOr<std::unique_ptr<RocksDbStorage>> RocksDbStorage::Open(const std::string& dir,
                                                               const RocksDbOptions& options) {
  if (options.max_batch_records == 0) return InvalidArgumentError("max_batch_records: must be >= 1");
  auto impl = std::make_unique<Impl>();
  if (!options.ack_ledger_path.empty()) {
    auto ledger = AckLedger::Open(options.ack_ledger_path);
    if (!ledger.ok()) return ledger.status();
    impl->ledger = std::move(*ledger);
  }
  MAPSERVER_RETURN_IF_ERROR(impl->db.Open(dir, options.wal_recovery));
  impl->log = std::make_unique<RocksScanLog>(impl->db, options, impl->ledger.get());
  impl->store = std::make_unique<RocksMapStore>(impl->db);
  impl->robots = std::make_unique<RocksRobotStore>(impl->db);
  return std::unique_ptr<RocksDbStorage>(new RocksDbStorage(std::move(impl)));
}

ScanLog& RocksDbStorage::scan_log() { return *impl_->log; }
AckLedger* RocksDbStorage::ack_ledger() { return impl_->ledger.get(); }
MapStore& RocksDbStorage::map_store() { return *impl_->store; }
RobotStore& RocksDbStorage::robot_store() { return *impl_->robots; }
uint64_t RocksDbStorage::log_writes() const { return impl_->log->writes(); }

}  // namespace mapserver::storage
