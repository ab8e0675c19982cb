#include "storage/jetstream_scan_log.h"

#include "storage/jetstream_common.h"

// GCC 12 reports a false -Wrestrict inside std::operator+(const char*, std::string&&) when
// inlined (GCC bug 105329); the error messages here are built that way.
#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC diagnostic ignored "-Wrestrict"
#endif

#include <algorithm>
#include <charconv>
#include <cstdio>
#include <map>
#include <mutex>
#include <sstream>

namespace mapserver::storage {
namespace {

constexpr int kKvUpdateTries = 8;

using jetstream::Hex;
using jetstream::NatsError;

// What the log knows of one robot of one map (its KV entry).
struct RobotState {
  uint64_t last_seq = 0;
  LogPosition last_position = 0;
  std::map<uint64_t, uint64_t> gaps;  // first -> last seq of each range the robot skipped
  uint64_t revision = 0;              // of the KV entry; 0: no entry yet

  bool Skipped(uint64_t seq) const {
    auto gap = gaps.upper_bound(seq);
    return gap != gaps.begin() && seq <= std::prev(gap)->second;
  }
  // Records `seq` stored at `position` (seq above last_seq).
  void Store(uint64_t seq, LogPosition position) {
    if (seq > last_seq + 1) gaps.emplace(last_seq + 1, seq - 1);
    last_seq = seq;
    last_position = position;
  }
  std::string Encode() const {
    std::string out = "v1 " + std::to_string(last_seq) + " " + std::to_string(last_position);
    for (const auto& [lo, hi] : gaps) out += " " + std::to_string(lo) + "-" + std::to_string(hi);
    return out;
  }
  static std::optional<RobotState> Decode(std::string_view text) {
    std::istringstream in{std::string(text)};
    std::string tag;
    RobotState s;
    if (!(in >> tag >> s.last_seq >> s.last_position) || tag != "v1") return std::nullopt;
    std::string gap;
    while (in >> gap) {
      const size_t dash = gap.find('-');
      if (dash == std::string::npos) return std::nullopt;
      uint64_t lo = 0, hi = 0;
      if (std::from_chars(gap.data(), gap.data() + dash, lo).ec != std::errc() ||
          std::from_chars(gap.data() + dash + 1, gap.data() + gap.size(), hi).ec != std::errc()) {
        return std::nullopt;
      }
      s.gaps.emplace(lo, hi);
    }
    return s;
  }
};

}  // namespace

struct JetStreamScanLog::Impl {
  std::unique_ptr<jetstream::Connection> connection;
  jsCtx* js = nullptr;

  struct MapLog {
    std::string map_id, hash, stream, subject_prefix;
    kvStore* kv = nullptr;
    std::mutex robots_mutex;
    std::map<std::string, std::shared_ptr<std::mutex>, std::less<>> robot_locks;  // guarded by robots_mutex
    std::shared_ptr<std::mutex> RobotLock(std::string_view robot_id) {
      std::lock_guard lock(robots_mutex);
      auto it = robot_locks.find(robot_id);
      if (it == robot_locks.end()) it = robot_locks.emplace(std::string(robot_id), std::make_shared<std::mutex>()).first;
      return it->second;
    }
    std::string Subject(std::string_view robot_id, uint64_t seq) const {
      return subject_prefix + "." + Hex(robot_id) + "." + std::to_string(seq);
    }
  };

  std::mutex maps_mutex;
  std::map<std::string, std::unique_ptr<MapLog>, std::less<>> maps;  // opened logs, guarded by maps_mutex

  ~Impl() {
    for (auto& [id, log] : maps) kvStore_Destroy(log->kv);
  }

  const JetStreamOptions& options() const { return connection->options(); }
  jsOptions RequestOptions() const { return connection->RequestOptions(); }

  std::string DescriptionOf(std::string_view map_id) const { return "mapserver scan log of map " + Hex(map_id); }

  // The map's log: nullptr when it has none yet and `create` is false.
  StatusOr<MapLog*> Open(std::string_view map_id, bool create) {
    std::lock_guard lock(maps_mutex);
    if (auto it = maps.find(map_id); it != maps.end()) return it->second.get();
    auto log = std::make_unique<MapLog>();
    log->map_id = std::string(map_id);
    log->hash = jetstream::NameHashOf(map_id);
    log->stream = "MAPLOG_" + log->hash;
    log->subject_prefix = "maplog." + log->hash;
    const std::string bucket = "MAPROBOTS_" + log->hash;
    const std::string description = DescriptionOf(map_id);
    jsOptions o = RequestOptions();
    jsErrCode jerr = static_cast<jsErrCode>(0);
    jsStreamInfo* info = nullptr;
    natsStatus s = js_GetStreamInfo(&info, js, log->stream.c_str(), &o, &jerr);
    if (s == NATS_NOT_FOUND || jerr == JSStreamNotFoundErr) {
      if (!create) return static_cast<MapLog*>(nullptr);
      const std::string subjects = log->subject_prefix + ".>";
      const char* subject_list[] = {subjects.c_str()};
      jsStreamConfig cfg;
      jsStreamConfig_Init(&cfg);
      cfg.Name = log->stream.c_str();
      cfg.Description = description.c_str();
      cfg.Subjects = subject_list;
      cfg.SubjectsLen = 1;
      cfg.Storage = js_FileStorage;
      cfg.Replicas = options().replicas;
      cfg.Duplicates = static_cast<int64_t>(1e9 * options().duplicate_window_s);
      // Full: refuse new frames (the robots resend them later), never drop acknowledged ones.
      cfg.MaxBytes = options().max_log_bytes;
      cfg.Discard = js_DiscardNew;
      jerr = static_cast<jsErrCode>(0);
      s = js_AddStream(&info, js, &cfg, &o, &jerr);
      if (s != NATS_OK && jerr == JSStreamNameExistErr) {  // another node created it meanwhile
        jerr = static_cast<jsErrCode>(0);
        s = js_GetStreamInfo(&info, js, log->stream.c_str(), &o, &jerr);
      }
    }
    if (s != NATS_OK) return NatsError("stream " + log->stream + " of map '" + std::string(map_id) + "'", s, jerr);
    const bool same_map = info->Config != nullptr && info->Config->Description != nullptr &&
                          description == info->Config->Description;
    jsStreamInfo_Destroy(info);
    if (!same_map) {
      return FailedPreconditionError("jetstream stream " + log->stream + " belongs to another map than '" +
                                     std::string(map_id) + "' (their ids hash alike)");
    }
    StatusOr<kvStore*> kv = connection->OpenBucket(bucket, description);
    if (!kv.ok()) return kv.status();
    log->kv = *kv;
    MapLog* raw = log.get();
    maps.emplace(std::string(map_id), std::move(log));
    return raw;
  }

  StatusOr<RobotState> LoadRobot(MapLog& log, std::string_view robot_id) {
    StatusOr<std::optional<jetstream::KvValue>> value = connection->KvGet(log.kv, Hex(robot_id));
    if (!value.ok()) return value.status();
    if (!value->has_value()) return RobotState{};
    std::optional<RobotState> state = RobotState::Decode((*value)->bytes);
    if (!state) return DataLossError("jetstream robot entry of '" + std::string(robot_id) + "' in map '" + log.map_id + "' is unreadable");
    state->revision = (*value)->revision;
    return *state;
  }

  // Writes `state` over the entry at state.revision; ABORTED when another writer came first.
  Status SaveRobot(MapLog& log, std::string_view robot_id, RobotState& state) {
    StatusOr<uint64_t> revision = jetstream::KvWriteIf(log.kv, Hex(robot_id), state.Encode(), state.revision);
    if (!revision.ok()) return revision.status();
    state.revision = *revision;
    return Status::Ok();
  }

  // Where the stored frame (robot, seq) is: 0 when it is not held (released, or never stored).
  StatusOr<LogPosition> PositionOf(MapLog& log, std::string_view robot_id, uint64_t seq) {
    jsOptions o = RequestOptions();
    jsErrCode jerr = static_cast<jsErrCode>(0);
    natsMsg* msg = nullptr;
    const std::string subject = log.Subject(robot_id, seq);
    const natsStatus s = js_GetLastMsg(&msg, js, log.stream.c_str(), subject.c_str(), &o, &jerr);
    if (s == NATS_NOT_FOUND || jerr == JSNoMessageFoundErr) return LogPosition{0};
    if (s != NATS_OK) return NatsError("lookup of " + subject, s, jerr);
    const LogPosition position = natsMsg_GetSequence(msg);
    natsMsg_Destroy(msg);
    return position;
  }

  // Publishes the frame at most once while held. Sets *duplicate when it was stored already.
  StatusOr<LogPosition> Publish(MapLog& log, const FrameId& frame, const std::string& bytes, bool* duplicate) {
    const std::string subject = log.Subject(frame.robot_id, frame.seq);
    const std::string msg_id = Hex(frame.robot_id) + "." + std::to_string(frame.seq);
    natsMsg* msg = nullptr;
    natsStatus s = natsMsg_Create(&msg, subject.c_str(), nullptr, bytes.data(), static_cast<int>(bytes.size()));
    if (s == NATS_OK) s = natsMsgHeader_Set(msg, "Nats-Msg-Id", msg_id.c_str());
    if (s == NATS_OK) s = natsMsgHeader_Set(msg, "Nats-Expected-Last-Subject-Sequence", "0");
    if (s != NATS_OK) {
      natsMsg_Destroy(msg);
      return NatsError("message for " + subject, s);
    }
    jsPubOptions po;
    jsPubOptions_Init(&po);
    po.MaxWait = static_cast<int64_t>(1000.0 * options().request_timeout_s);
    jsPubAck* ack = nullptr;
    jsErrCode jerr = static_cast<jsErrCode>(0);
    s = js_PublishMsg(&ack, js, msg, &po, &jerr);
    natsMsg_Destroy(msg);
    if (s == NATS_OK) {
      const LogPosition position = ack->Sequence;
      *duplicate = ack->Duplicate;
      jsPubAck_Destroy(ack);
      return position;
    }
    if (jerr == JSStreamWrongLastSequenceErr) {  // held already: stored by an append not acknowledged
      *duplicate = true;
      return PositionOf(log, frame.robot_id, frame.seq);
    }
    if (jerr == JSStreamStoreFailedErr || jerr == JSStorageResourcesExceededErr || jerr == JSInsufficientResourcesErr) {
      return ResourceExhaustedError("jetstream scan log of map '" + log.map_id + "' is full (at most " +
                                    std::to_string(options().max_log_bytes) + " bytes, or the servers' storage): frame " +
                                    std::to_string(frame.seq) + " of robot '" + frame.robot_id +
                                    "' was not stored; send it again once the map's flushed frames are released");
    }
    return NatsError("publish of " + subject, s, jerr);
  }

  StatusOr<AppendResult> Append(std::string_view map_id, const FrameId& frame, const std::string& bytes) {
    StatusOr<MapLog*> opened = Open(map_id, true);
    if (!opened.ok()) return opened.status();
    MapLog& log = **opened;
    const std::shared_ptr<std::mutex> robot_lock = log.RobotLock(frame.robot_id);
    std::lock_guard lock(*robot_lock);
    StatusOr<RobotState> state = LoadRobot(log, frame.robot_id);
    if (!state.ok()) return state.status();
    if (frame.seq <= state->last_seq) {
      if (state->Skipped(frame.seq)) return InvalidArgumentError(SkippedSeqMessage(frame.seq, state->last_seq));
      StatusOr<LogPosition> original = PositionOf(log, frame.robot_id, frame.seq);
      if (!original.ok()) return original.status();
      return AppendResult{*original, true};
    }
    bool duplicate = false;
    StatusOr<LogPosition> position = Publish(log, frame, bytes, &duplicate);
    if (!position.ok()) return position.status();
    // Durable in the stream; acknowledged once the robot's entry says so too.
    for (int attempt = 0;; ++attempt) {
      if (state->last_seq >= frame.seq) break;  // another node recorded it meanwhile
      state->Store(frame.seq, *position);
      const Status saved = SaveRobot(log, frame.robot_id, *state);
      if (saved.ok()) break;
      if (saved.code() != StatusCode::kAborted || attempt + 1 == kKvUpdateTries) return saved;
      state = LoadRobot(log, frame.robot_id);
      if (!state.ok()) return state.status();
    }
    return AppendResult{*position, duplicate};
  }

  // The stream's first and last sequence (0, 0 for a map without a log).
  StatusOr<LogStats> StatsOf(MapLog& log) {
    jsOptions o = RequestOptions();
    jsErrCode jerr = static_cast<jsErrCode>(0);
    jsStreamInfo* info = nullptr;
    const natsStatus s = js_GetStreamInfo(&info, js, log.stream.c_str(), &o, &jerr);
    if (s != NATS_OK) return NatsError("stream info of " + log.stream, s, jerr);
    const LogStats stats{info->State.FirstSeq, info->State.LastSeq, info->State.Bytes};
    jsStreamInfo_Destroy(info);
    return stats;
  }

  StatusOr<std::pair<uint64_t, uint64_t>> Bounds(MapLog& log) {
    StatusOr<LogStats> stats = StatsOf(log);
    if (!stats.ok()) return stats.status();
    return std::pair<uint64_t, uint64_t>{stats->first_position, stats->last_position};
  }
};

StatusOr<std::unique_ptr<JetStreamScanLog>> JetStreamScanLog::Connect(const JetStreamOptions& options) {
  auto impl = std::make_unique<Impl>();
  StatusOr<std::unique_ptr<jetstream::Connection>> connection = jetstream::Connection::Open(options);
  if (!connection.ok()) return connection.status();
  impl->connection = std::move(*connection);
  impl->js = impl->connection->js();
  return std::unique_ptr<JetStreamScanLog>(new JetStreamScanLog(std::move(impl)));
}

JetStreamScanLog::JetStreamScanLog(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
JetStreamScanLog::~JetStreamScanLog() = default;

void JetStreamScanLog::Append(std::string_view map_id, const FrameId& frame, std::string bytes, AppendDone done) {
  const Status valid = ValidateAppend(map_id, frame);
  if (!valid.ok()) {
    done(valid);
    return;
  }
  done(impl_->Append(map_id, frame, bytes));
}

StatusOr<std::optional<uint64_t>> JetStreamScanLog::LastFor(std::string_view map_id, std::string_view robot_id) {
  StatusOr<Impl::MapLog*> log = impl_->Open(map_id, false);
  if (!log.ok()) return log.status();
  if (*log == nullptr) return std::optional<uint64_t>{};
  StatusOr<RobotState> state = impl_->LoadRobot(**log, robot_id);
  if (!state.ok()) return state.status();
  if (state->last_seq == 0) return std::optional<uint64_t>{};
  return std::optional<uint64_t>{state->last_seq};
}

StatusOr<LogPosition> JetStreamScanLog::LastPosition(std::string_view map_id) {
  StatusOr<Impl::MapLog*> log = impl_->Open(map_id, false);
  if (!log.ok()) return log.status();
  if (*log == nullptr) return LogPosition{0};
  auto bounds = impl_->Bounds(**log);
  if (!bounds.ok()) return bounds.status();
  return bounds->second;
}

StatusOr<LogStats> JetStreamScanLog::Stats(std::string_view map_id) {
  StatusOr<Impl::MapLog*> log = impl_->Open(map_id, false);
  if (!log.ok()) return log.status();
  if (*log == nullptr) return LogStats{0, 0, uint64_t{0}};
  return impl_->StatsOf(**log);
}

Status JetStreamScanLog::Replay(std::string_view map_id, LogPosition from_position, const RecordVisitor& visit) {
  StatusOr<Impl::MapLog*> opened = impl_->Open(map_id, false);
  if (!opened.ok()) return opened.status();
  if (*opened == nullptr) return Status::Ok();
  Impl::MapLog& log = **opened;
  auto bounds = impl_->Bounds(log);
  if (!bounds.ok()) return bounds.status();
  const auto [first, last] = *bounds;
  const std::string prefix = log.subject_prefix + ".";
  for (uint64_t position = std::max<uint64_t>({from_position, first, 1}); position <= last; ++position) {
    jsOptions o = impl_->RequestOptions();
    jsErrCode jerr = static_cast<jsErrCode>(0);
    natsMsg* msg = nullptr;
    const natsStatus s = js_GetMsg(&msg, impl_->js, log.stream.c_str(), position, &o, &jerr);
    if (s == NATS_NOT_FOUND || jerr == JSNoMessageFoundErr) continue;  // released meanwhile
    if (s != NATS_OK) return NatsError("read of " + log.stream + " at " + std::to_string(position), s, jerr);
    // Subject: <prefix>.<robot hex>.<seq>.
    const std::string_view subject = natsMsg_GetSubject(msg);
    const size_t dot = subject.rfind('.');
    std::optional<std::string> robot;
    uint64_t seq = 0;
    if (subject.substr(0, prefix.size()) == prefix && dot != std::string_view::npos && dot > prefix.size()) {
      robot = jetstream::Unhex(subject.substr(prefix.size(), dot - prefix.size()));
      if (std::from_chars(subject.data() + dot + 1, subject.data() + subject.size(), seq).ec != std::errc()) robot.reset();
    }
    if (!robot) {
      const std::string bad(subject);
      natsMsg_Destroy(msg);
      return DataLossError("jetstream record " + std::to_string(position) + " of map '" + std::string(map_id) +
                           "' has an unreadable subject '" + bad + "'");
    }
    const LogRecord record{position, FrameId{*robot, seq},
                           std::string_view(natsMsg_GetData(msg), static_cast<size_t>(natsMsg_GetDataLength(msg))),
                           std::string_view()};  // no notes kept (KeepsNotes false)
    const bool more = visit(record);
    natsMsg_Destroy(msg);
    if (!more) break;
  }
  return Status::Ok();
}

Status JetStreamScanLog::Ping(double timeout_s) const { return impl_->connection->Ping(timeout_s); }

Status JetStreamScanLog::Release(std::string_view map_id, LogPosition upto_position) {
  StatusOr<Impl::MapLog*> opened = impl_->Open(map_id, false);
  if (!opened.ok()) return opened.status();
  if (*opened == nullptr || upto_position == 0) return Status::Ok();
  Impl::MapLog& log = **opened;
  auto bounds = impl_->Bounds(log);
  if (!bounds.ok()) return bounds.status();
  // A purge past the last record would move the next position past it too: positions must
  // stay dense, so it stops at the last record.
  const uint64_t upto = std::min<uint64_t>(upto_position, bounds->second);
  if (upto == 0 || upto < bounds->first) return Status::Ok();
  jsOptions o = impl_->RequestOptions();
  o.Stream.Purge.Sequence = upto + 1;  // purges below it
  jsErrCode jerr = static_cast<jsErrCode>(0);
  const natsStatus s = js_PurgeStream(impl_->js, log.stream.c_str(), &o, &jerr);
  if (s != NATS_OK) return NatsError("purge of " + log.stream + " up to " + std::to_string(upto), s, jerr);
  return Status::Ok();
}

}  // namespace mapserver::storage
