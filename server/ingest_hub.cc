#include "server/ingest_hub.h"

#include <sched.h>
#include <sys/resource.h>
#include <sys/syscall.h>
#include <unistd.h>

#include <algorithm>
#include <cerrno>
#include <cstring>
#include <bit>
#include <string_view>

#include <spdlog/spdlog.h>

#include "proto/convert.h"
#include "server/pipeline/map_static_view.h"

namespace mapserver {
namespace {

// A scan-log record as the frame it logged, for replay at a start and for a cluster writer's
// fill: DATA_LOSS when the bytes are no ScanFrame, the decoder's error when the frame is bad.
StatusOr<pipeline::IngestFrame> DecodeLoggedFrame(const std::string& map_id, const storage::LogRecord& record,
                                                  const pipeline::FrameLimits& limits) {
  v1::ScanFrame wire;
  if (!wire.ParseFromArray(record.bytes.data(), static_cast<int>(record.bytes.size()))) {
    return DataLossError("scan log of map " + map_id + ": record " + std::to_string(record.position) +
                         " is not a ScanFrame");
  }
  return pipeline::DecodeScanFrame(wire, limits);
}

}  // namespace

v1::PoseEstimate PoseToProto(const RobotPose& p) {
  v1::PoseEstimate out;
  out.set_robot_id(p.robot_id);
  out.set_map_id(p.map_id);
  out.set_timestamp_s(p.timestamp_s);
  out.set_seq(p.seq);
  *out.mutable_t_map_base() = proto::TransformToProto(p.pose.T_map_base);
  *out.mutable_t_map_sensor() = proto::TransformToProto(p.pose.T_map_sensor);
  switch (p.pose.source) {
    case pipeline::PoseSource::kProvided:
      out.set_source(v1::POSE_SOURCE_PROVIDED);
      break;
    case pipeline::PoseSource::kLocalized:
      out.set_source(v1::POSE_SOURCE_LOCALIZED);
      break;
    case pipeline::PoseSource::kOdometry:
      out.set_source(v1::POSE_SOURCE_ODOMETRY);
      break;
    case pipeline::PoseSource::kRegistered:
      out.set_source(v1::POSE_SOURCE_REGISTERED);
      break;
  }
  out.set_probabilities_source(p.probabilities_source);
  out.set_converged(p.pose.source == pipeline::PoseSource::kProvided ||
                    ((p.pose.source == pipeline::PoseSource::kLocalized ||
                      p.pose.source == pipeline::PoseSource::kRegistered) &&
                     p.pose.converged));
  if (p.pose.covariance_x_y_yaw) {
    for (int r = 0; r < 3; ++r) {
      for (int c = 0; c < 3; ++c) out.add_covariance_x_y_yaw((*p.pose.covariance_x_y_yaw)(r, c));
    }
  }
  if (p.base_geodetic) {
    out.mutable_base_geodetic()->set_lat_deg(p.base_geodetic->lat_deg);
    out.mutable_base_geodetic()->set_lon_deg(p.base_geodetic->lon_deg);
    out.mutable_base_geodetic()->set_alt_m(p.base_geodetic->alt_m);
  }
  return out;
}

void SourceRunsToProto(const std::vector<pipeline::SourceRun>& runs, v1::RobotInfo* robot) {
  for (const pipeline::SourceRun& run : runs) {
    v1::ProbabilitiesSourceRun* out = robot->add_probabilities_sources();
    out->set_source(run.source);
    out->set_first_seq(run.first_seq);
    out->set_last_seq(run.last_seq);
    out->set_frames(run.frames);
  }
}

int UsableCores() {
  cpu_set_t allowed;
  CPU_ZERO(&allowed);
  if (sched_getaffinity(0, sizeof(allowed), &allowed) == 0) return std::max(1, CPU_COUNT(&allowed));
  return std::max(1, static_cast<int>(std::thread::hardware_concurrency()));
}

IngestHub::IngestHub(MapRuntime& runtime, IngestHubOptions options)
    : runtime_(runtime),
      options_(std::move(options)),
      estimate_workers_(options_.estimate_workers > 0 ? options_.estimate_workers : UsableCores()) {}

IngestHub::~IngestHub() { Stop(); }

void IngestHub::Stop() {
  std::vector<std::thread> workers;
  {
    std::lock_guard lock(mutex_);
    if (stopping_) return;
    stopping_ = true;
    for (auto& [id, q] : maps_) {
      for (std::thread& worker : q->workers) workers.push_back(std::move(worker));
      q->workers.clear();
      if (q->committer.joinable()) workers.push_back(std::move(q->committer));
    }
  }
  changed_.notify_all();
  for (std::thread& t : workers) t.join();
}

StatusOr<IngestHub::MapQueue*> IngestHub::QueueFor(const std::shared_ptr<MapHandle>& map) {
  auto it = maps_.find(map->info().map_id);
  if (it != maps_.end()) return it->second.get();
  StatusOr<storage::LogPosition> last = runtime_.scan_log().LastPosition(map->info().map_id);
  if (!last.ok()) return last.status();
  auto q = std::make_unique<MapQueue>();
  q->map = map;
  AdvancePast(*q, *last);
  MapQueue* raw = q.get();
  maps_.emplace(map->info().map_id, std::move(q));
  return raw;
}

Status IngestHub::PrepareMap(const std::shared_ptr<MapHandle>& map) {
  std::lock_guard lock(mutex_);
  if (stopping_) return UnavailableError("the server is shutting down");
  StatusOr<MapQueue*> q = QueueFor(map);
  if (!q.ok()) return q.status();
  while (static_cast<int>((*q)->workers.size()) < estimate_workers_) {
    (*q)->workers.emplace_back([this, raw = *q] { RunWorker(raw); });
  }
  if (!(*q)->committer.joinable()) (*q)->committer = std::thread([this, raw = *q] { RunCommitter(raw); });
  return Status::Ok();
}

Status IngestHub::ReplayRecord(MapHandle& handle, const storage::LogRecord& record) {
  StatusOr<std::shared_ptr<MapHandle>> shared = runtime_.FindMap(handle.info().map_id);
  if (!shared.ok()) return shared.status();
  MapQueue* q = nullptr;
  {
    std::lock_guard lock(mutex_);
    StatusOr<MapQueue*> found = QueueFor(*shared);
    if (!found.ok()) return found.status();
    q = *found;
    AdvancePast(*q, record.position);  // a record that fails below is skipped, not waited for
  }
  StatusOr<pipeline::IngestFrame> decoded = DecodeLoggedFrame(handle.info().map_id, record, options_.limits);
  if (!decoded.ok()) return decoded.status();
  std::optional<pipeline::MapAnswers> answers;
  if (!record.note.empty()) {
    StatusOr<pipeline::MapAnswers> kept = pipeline::DecodeMapAnswers(record.note);
    if (kept.ok()) {
      answers = std::move(*kept);
    } else {  // the map answers again
      spdlog::warn("map {}: the note beside log position {} is not used: {}", handle.info().map_id, record.position,
                   kept.status().ToString());
    }
  }
  return Integrate(*q, record.position, record.frame.robot_id, *decoded, answers ? &*answers : nullptr);
}

bool IngestHub::Enqueue(const std::shared_ptr<MapHandle>& map, storage::LogPosition position, std::string robot_id,
                        std::shared_ptr<const pipeline::IngestFrame> frame) {
  if (!map->writer()) return false;  // the map's writer (another node) integrates it from the shared log
  {
    std::lock_guard lock(mutex_);
    StatusOr<MapQueue*> q = QueueFor(map);
    if (!q.ok()) {
      spdlog::error("map {}: frame at log position {} not queued ({}); it is replayed at the next start",
                    map->info().map_id, position, q.status().ToString());
      return false;
    }
    MapQueue& queue = **q;
    if (position < queue.arrived_below || queue.queue.count(position) > 0) {
      // In cluster mode FillFromLog may have read it from the log before its `done` came.
      if (runtime_.scan_log().SharedByNodes()) return false;
      spdlog::warn("map {}: frame at log position {} queued twice or after recovery; ignored", map->info().map_id,
                   position);
      return false;
    }
    queue.queue.emplace(position, Pending{position, std::move(robot_id), std::move(frame), Clock::now()});
    while (queue.queue.count(queue.arrived_below) > 0) ++queue.arrived_below;
  }
  changed_.notify_all();
  return true;
}

StatusOr<size_t> IngestHub::FillFromLog(const std::shared_ptr<MapHandle>& map) {
  if (!map->writer()) return size_t{0};
  MAPSERVER_RETURN_IF_ERROR(PrepareMap(map));
  MapQueue* q = nullptr;
  storage::LogPosition from = 0;
  size_t room = 0;
  {
    std::lock_guard lock(mutex_);
    StatusOr<MapQueue*> found = QueueFor(map);
    if (!found.ok()) return found.status();
    q = *found;
    if (q->queue.size() >= options_.max_pending_frames) return size_t{0};
    from = q->arrived_below;
    room = options_.max_pending_frames - q->queue.size();
  }
  const std::string& map_id = map->info().map_id;
  const auto queued_here = [&](storage::LogPosition position) {
    std::lock_guard lock(mutex_);
    return q->queue.count(position) > 0;
  };
  size_t visited = 0, queued = 0;
  Status error = Status::Ok();
  MAPSERVER_RETURN_IF_ERROR(runtime_.scan_log().Replay(map_id, from, [&](const storage::LogRecord& record) {
    if (visited++ == 0) {
      // A reader node may have given the map its origin (the first GNSS fix) before logging a
      // frame; a read of the map record, only where the map has none.
      error = runtime_.AdoptStoredOrigin(*map);
      if (!error.ok()) return false;
    }
    if (queued_here(record.position)) return visited < room;  // appended here, `done` already came
    StatusOr<pipeline::IngestFrame> decoded = DecodeLoggedFrame(map_id, record, options_.limits);
    if (!decoded.ok()) {
      // A record the pipeline cannot take would stop the map for good: it is skipped below (as
      // replay at a start skips it), with an error.
      spdlog::error("map {}: logged frame at position {} skipped: {}", map_id, record.position,
                    decoded.status().ToString());
      std::lock_guard lock(mutex_);
      if (q->arrived_below == record.position) AdvancePast(*q, record.position);
      return false;  // the next fill goes on after it
    }
    if (Enqueue(map, record.position, record.frame.robot_id,
                std::make_shared<const pipeline::IngestFrame>(std::move(*decoded)))) {
      ++queued;
    }
    return visited < room;
  }));
  MAPSERVER_RETURN_IF_ERROR(error);
  if (queued > 0) spdlog::debug("map {}: {} frames queued from the log after position {}", map_id, queued, from - 1);
  return queued;
}

Status IngestHub::TakeOver(const std::shared_ptr<MapHandle>& map, storage::LogPosition applied,
                           const std::vector<storage::RobotCheckpoint>& stored) {
  MAPSERVER_RETURN_IF_ERROR(PrepareMap(map));
  {
    std::lock_guard lock(mutex_);
    StatusOr<MapQueue*> q = QueueFor(map);
    if (!q.ok()) return q.status();
    MapQueue& queue = **q;
    if (!queue.estimating.empty() || !queue.prepared.empty()) {
      return FailedPreconditionError("map " + map->info().map_id + ": frames are being integrated here already");
    }
    queue.queue.clear();
    queue.arrived_below = applied + 1;
    queue.next_commit = applied + 1;
    std::lock_guard robots_lock(queue.robots_mutex);
    queue.robots.clear();  // each robot starts again from its stored checkpoint
  }
  {
    std::lock_guard lock(mutex_);
    MapQueue* q = FindQueue(map->info().map_id);
    std::lock_guard checkpoints_lock(q->checkpoints_mutex);
    q->checkpoints.clear();
    q->last_reported = applied;
  }
  RestoreCheckpoints(map, stored);
  return Status::Ok();
}

storage::LogPosition IngestHub::taken_position(const std::string& map_id) const {
  std::lock_guard lock(mutex_);
  auto it = maps_.find(map_id);
  return it == maps_.end() ? 0 : it->second->next_commit - 1;
}

size_t IngestHub::pending(const std::string& map_id) const {
  std::lock_guard lock(mutex_);
  auto it = maps_.find(map_id);
  return it == maps_.end() ? 0 : it->second->queue.size();
}

std::optional<PipelineMetricsSnapshot> IngestHub::Metrics(const std::string& map_id) const {
  std::lock_guard lock(mutex_);
  auto it = maps_.find(map_id);
  if (it == maps_.end()) return std::nullopt;
  return ReadPipelineMetrics(*it->second->metrics);
}

namespace {

double SecondsBetween(std::chrono::steady_clock::time_point a, std::chrono::steady_clock::time_point b) {
  return std::chrono::duration<double>(b - a).count();
}

// Adds `nice` to the calling thread's nice value (at most 19); the threads it starts later
// inherit it. On Linux a nice value belongs to a thread: setpriority with a thread id changes
// that thread only. Raising it needs no privilege.
void AddToThisThreadNice(int nice) {
  if (nice == 0) return;
  const auto tid = static_cast<id_t>(syscall(SYS_gettid));
  errno = 0;
  const int current = getpriority(PRIO_PROCESS, tid);  // -1 is a valid value: check errno
  if (errno != 0 || setpriority(PRIO_PROCESS, tid, std::min(19, current + nice)) != 0) {
    spdlog::warn("pipeline thread: cannot add {} to its nice value: {}", nice, std::strerror(errno));
  }
}

}  // namespace

void IngestHub::WaitForRoom(const std::string& map_id, const std::function<bool()>& give_up) {
  std::unique_lock lock(mutex_);
  const auto room = [&] {
    if (stopping_) return true;
    auto it = maps_.find(map_id);
    return it == maps_.end() || it->second->queue.size() < options_.max_pending_frames;
  };
  while (!room()) {
    if (give_up()) return;
    changed_.wait_for(lock, std::chrono::milliseconds(100));
  }
}

void IngestHub::AdvancePast(MapQueue& q, storage::LogPosition position) {
  q.arrived_below = std::max(q.arrived_below, position + 1);
  q.next_commit = std::max(q.next_commit, position + 1);
}

std::map<storage::LogPosition, IngestHub::Pending>::iterator IngestHub::NextToEstimate(MapQueue& q) {
  const size_t in_flight = q.estimating.size() + q.prepared.size();
  if (in_flight >= static_cast<size_t>(estimate_workers_) + kMaxPrepared) return q.queue.end();
  // The queue holds at most max_pending_frames: a linear look back at the earlier ones costs
  // less than a set built on every wake-up.
  for (auto it = q.queue.begin(); it != q.queue.end() && it->first < q.arrived_below; ++it) {
    const std::string& robot = it->second.robot_id;
    if (q.estimating.count(robot) > 0) continue;
    const bool earlier_queued = std::any_of(q.queue.begin(), it, [&](const auto& e) { return e.second.robot_id == robot; });
    if (!earlier_queued) return it;
  }
  return q.queue.end();
}

void IngestHub::RunWorker(MapQueue* q) {
  AddToThisThreadNice(options_.thread_nice);
  std::unique_lock lock(mutex_);
  while (true) {
    auto next = q->queue.end();
    changed_.wait(lock, [&] { return stopping_ || (next = NextToEstimate(*q)) != q->queue.end(); });
    if (stopping_) return;
    Pending frame = std::move(next->second);
    q->queue.erase(next);
    q->estimating.insert(frame.robot_id);
    lock.unlock();
    changed_.notify_all();  // room for the sessions
    if (options_.before_estimate) options_.before_estimate(frame.robot_id, frame.frame->seq);
    std::optional<pipeline::PreparedFrame> estimated;
    if (q->map->writer()) {  // else this node lost the map's lease: its new writer integrates the frame
      StatusOr<pipeline::RobotPipeline*> robot = PipelineFor(*q, frame.robot_id);
      StatusOr<pipeline::PreparedFrame> prepared =
          robot.ok() ? TimedPrepare(*q, **robot, *frame.frame) : StatusOr<pipeline::PreparedFrame>(robot.status());
      if (prepared.ok()) {
        KeepCheckpoint(*q, frame.position, frame.robot_id, *frame.frame, (*robot)->State());
        estimated = std::move(*prepared);
      } else {
        spdlog::error("map {}: frame {}/{} at log position {} not integrated: {}", q->map->info().map_id,
                      frame.robot_id, frame.frame->seq, frame.position, prepared.status().ToString());
      }
    }
    lock.lock();
    q->estimating.erase(frame.robot_id);
    q->prepared.emplace(frame.position, Prepared{frame.position, std::move(frame.robot_id), std::move(frame.frame),
                                                 std::move(estimated), frame.durable_at});
    changed_.notify_all();  // the committer's next frame, or the robot's next one
  }
}

void IngestHub::RunCommitter(MapQueue* q) {
  AddToThisThreadNice(options_.thread_nice);
  std::unique_lock lock(mutex_);
  while (true) {
    changed_.wait(lock, [&] {
      return stopping_ || (!q->prepared.empty() && q->prepared.begin()->first == q->next_commit);
    });
    if (stopping_) return;
    Prepared next = std::move(q->prepared.begin()->second);
    q->prepared.erase(q->prepared.begin());
    q->next_commit = next.position + 1;
    lock.unlock();
    changed_.notify_all();  // room for the workers
    if (next.prepared) {
      std::shared_lock role(q->map->role_mutex());
      if (q->map->writer()) {  // else this node lost the map's lease: its new writer integrates it
        const pipeline::FrameResult result = TimedCommit(*q, next.position, std::move(*next.prepared), *next.frame);
        Finish(*q, next.position, next.robot_id, *next.frame, result);
        q->metrics->durable_to_integrated.Observe(SecondsBetween(next.durable_at, Clock::now()));
      }
    }
    lock.lock();
  }
}

StatusOr<pipeline::RobotPipeline*> IngestHub::PipelineFor(MapQueue& q, const std::string& robot_id) {
  std::lock_guard robots_lock(q.robots_mutex);
  auto& robot = q.robots[robot_id];
  if (!robot) {
    pipeline::RoadLocalization roads;
    if (const auto& map_roads = q.map->roads(); map_roads != nullptr) {
      std::shared_ptr<const localization::RoadClassifier> classifier;
      {
        std::lock_guard lock(mutex_);
        classifier = RoadClassifierLocked();
      }
      if (classifier != nullptr) {
        roads.field = map_roads->osm.localization_field;
        roads.classifier = std::move(classifier);
        if (const auto projection = q.map->projection()) roads.projection = *projection;
      }
    }
    pipeline::MapLocalization in_map;
    if (options_.scan_to_map) {
      // The view reads the map the queue holds (q.map outlives q.robots).
      in_map.map = std::make_shared<pipeline::MapStaticView>(q.map->map());
      if (const auto projection = q.map->projection()) in_map.projection = *projection;
    }
    StatusOr<std::unique_ptr<pipeline::RobotPipeline>> made = pipeline::RobotPipeline::Create(
        robot_id, options_.dynamics, std::move(roads), options_.map_evidence, std::move(in_map), options_.sweep);
    if (!made.ok()) {
      q.robots.erase(robot_id);
      return made.status();
    }
    robot = std::move(*made);
  }
  return robot.get();
}

void IngestHub::Finish(MapQueue& q, storage::LogPosition position, const std::string& robot_id,
                       const pipeline::IngestFrame& frame, const pipeline::FrameResult& result) {
  // A localized frame whose filter has not converged is not in the map: nothing to report.
  if (result.integrated) {
    runtime_.OnIntegrated(q.map->info().map_id, result.integration.scan, position);
    q.metrics->CountIntegrated(frame.points_sensor.size());
  } else {
    spdlog::debug("map {}: frame at log position {} (robot {} seq {}) not integrated: its pose is not converged",
                  q.map->info().map_id, position, robot_id, frame.seq);
  }
  {
    // A later flush stores the map as of a position at or above every one reported so far:
    // the robot's checkpoints before its latest one at or below that are not needed any more
    // (unless a flush is choosing its position right now).
    std::lock_guard lock(q.checkpoints_mutex);
    if (result.integrated) q.last_reported = std::max(q.last_reported, position);
    auto it = q.checkpoints.find(robot_id);
    if (it != q.checkpoints.end() && q.flush_pins == 0) {
      std::deque<Checkpoint>& recent = it->second.recent;
      size_t keep_from = 0;
      for (size_t i = 0; i < recent.size() && recent[i].position <= q.last_reported; ++i) keep_from = i;
      recent.erase(recent.begin(), recent.begin() + static_cast<std::ptrdiff_t>(keep_from));
    }
  }
  std::optional<localization::GeoPoint> geodetic;
  if (const auto projection = q.map->projection()) geodetic = projection->ToGeodetic(result.pose.T_map_base.translation());
  PublishPose(RobotPose{robot_id, q.map->info().map_id, frame.seq, frame.timestamp_s, result.pose, geodetic,
                        result.probabilities_source});
}

Status IngestHub::Integrate(MapQueue& q, storage::LogPosition position, const std::string& robot_id,
                            const pipeline::IngestFrame& frame, const pipeline::MapAnswers* replayed) {
  StatusOr<pipeline::RobotPipeline*> robot = PipelineFor(q, robot_id);
  if (!robot.ok()) return robot.status();
  StatusOr<pipeline::PreparedFrame> prepared = TimedPrepare(q, **robot, frame, replayed);
  if (!prepared.ok()) return prepared.status();
  KeepCheckpoint(q, position, robot_id, frame, (*robot)->State());
  Finish(q, position, robot_id, frame, TimedCommit(q, position, std::move(*prepared), frame));
  return Status::Ok();
}

// --- Checkpoints ---

namespace {

constexpr char kCheckpointMagic[] = "RC1";

std::string EncodeCheckpoint(uint64_t seq, double timestamp_s, const pipeline::PipelineState& state) {
  std::string out = kCheckpointMagic;
  for (int i = 0; i < 8; ++i) out.push_back(static_cast<char>((seq >> (8 * i)) & 0xffu));
  const uint64_t time_bits = std::bit_cast<uint64_t>(timestamp_s);
  for (int i = 0; i < 8; ++i) out.push_back(static_cast<char>((time_bits >> (8 * i)) & 0xffu));
  return out + pipeline::EncodePipelineState(state);
}

struct DecodedCheckpoint {
  uint64_t seq = 0;
  double timestamp_s = 0.0;
  pipeline::PipelineState state;
};

StatusOr<DecodedCheckpoint> DecodeCheckpoint(std::string_view bytes) {
  const size_t header = sizeof(kCheckpointMagic) - 1 + 16;
  if (bytes.size() < header || bytes.substr(0, 3) != kCheckpointMagic) {
    return DataLossError("robot checkpoint: not a checkpoint of this version");
  }
  DecodedCheckpoint out;
  uint64_t time_bits = 0;
  for (size_t i = 0; i < 8; ++i) {
    out.seq |= static_cast<uint64_t>(static_cast<unsigned char>(bytes[3 + i])) << (8 * i);
    time_bits |= static_cast<uint64_t>(static_cast<unsigned char>(bytes[11 + i])) << (8 * i);
  }
  out.timestamp_s = std::bit_cast<double>(time_bits);
  auto state = pipeline::DecodePipelineState(bytes.substr(header));
  if (!state.ok()) return state.status();
  out.state = std::move(*state);
  return out;
}

}  // namespace

IngestHub::MapQueue* IngestHub::FindQueue(const std::string& map_id) {
  auto it = maps_.find(map_id);
  return it == maps_.end() ? nullptr : it->second.get();
}

void IngestHub::KeepCheckpoint(MapQueue& q, storage::LogPosition position, const std::string& robot_id,
                               const pipeline::IngestFrame& frame, pipeline::PipelineState state) {
  std::lock_guard lock(q.checkpoints_mutex);
  RobotCheckpoints& robot = q.checkpoints[robot_id];
  robot.sources = state.sources;
  robot.recent.push_back(Checkpoint{position, frame.seq, frame.timestamp_s, std::move(state)});
}

std::vector<pipeline::SourceRun> IngestHub::ProbabilitiesSources(const std::string& map_id,
                                                                 const std::string& robot_id) const {
  std::lock_guard lock(mutex_);
  const auto q = maps_.find(map_id);
  if (q == maps_.end()) return {};
  std::lock_guard checkpoints_lock(q->second->checkpoints_mutex);
  const auto it = q->second->checkpoints.find(robot_id);
  return it == q->second->checkpoints.end() ? std::vector<pipeline::SourceRun>{} : it->second.sources;
}

void IngestHub::BeginFlush(const std::string& map_id) {
  MapQueue* q = nullptr;
  {
    std::lock_guard lock(mutex_);
    q = FindQueue(map_id);
  }
  if (q == nullptr) return;
  std::lock_guard lock(q->checkpoints_mutex);
  ++q->flush_pins;
}

void IngestHub::EndFlush(const std::string& map_id) {
  MapQueue* q = nullptr;
  {
    std::lock_guard lock(mutex_);
    q = FindQueue(map_id);
  }
  if (q == nullptr) return;
  std::lock_guard lock(q->checkpoints_mutex);
  q->flush_pins = std::max(0, q->flush_pins - 1);
}

std::vector<std::pair<storage::LogPosition, storage::RobotCheckpoint>> IngestHub::CheckpointsAt(
    const std::string& map_id, storage::LogPosition applied) {
  std::vector<std::pair<storage::LogPosition, storage::RobotCheckpoint>> out;
  MapQueue* q = nullptr;
  {
    std::lock_guard lock(mutex_);
    q = FindQueue(map_id);
  }
  if (q == nullptr) return out;
  std::lock_guard lock(q->checkpoints_mutex);
  for (const auto& [robot_id, robot] : q->checkpoints) {
    const Checkpoint* at = nullptr;
    for (const Checkpoint& c : robot.recent) {
      if (c.position > applied) break;
      at = &c;
    }
    if (at == nullptr || at->position <= robot.stored) continue;
    out.push_back({at->position, storage::RobotCheckpoint{robot_id, EncodeCheckpoint(at->seq, at->timestamp_s, at->state)}});
  }
  return out;
}

void IngestHub::CheckpointsStored(const std::string& map_id,
                                  const std::vector<std::pair<storage::LogPosition, std::string>>& robots) {
  MapQueue* q = nullptr;
  {
    std::lock_guard lock(mutex_);
    q = FindQueue(map_id);
  }
  if (q == nullptr) return;
  std::lock_guard lock(q->checkpoints_mutex);
  for (const auto& [position, robot_id] : robots) {
    RobotCheckpoints& robot = q->checkpoints[robot_id];
    robot.stored = std::max(robot.stored, position);
  }
}

void IngestHub::RestoreCheckpoints(const std::shared_ptr<MapHandle>& map,
                                   const std::vector<storage::RobotCheckpoint>& stored) {
  MapQueue* q = nullptr;
  {
    std::lock_guard lock(mutex_);
    StatusOr<MapQueue*> found = QueueFor(map);
    if (!found.ok()) {
      spdlog::error("map {}: checkpoints not restored: {}", map->info().map_id, found.status().ToString());
      return;
    }
    q = *found;
  }
  for (const storage::RobotCheckpoint& checkpoint : stored) {
    auto decoded = DecodeCheckpoint(checkpoint.bytes);
    StatusOr<pipeline::RobotPipeline*> robot =
        decoded.ok() ? PipelineFor(*q, checkpoint.robot_id) : StatusOr<pipeline::RobotPipeline*>(decoded.status());
    if (!robot.ok()) {
      spdlog::error("map {} robot {}: checkpoint not restored (the robot's pipeline starts afresh): {}",
                    map->info().map_id, checkpoint.robot_id, robot.status().ToString());
      continue;
    }
    if (decoded->state.poses.last) {
      std::optional<localization::GeoPoint> geodetic;
      if (const auto projection = map->projection()) {
        geodetic = projection->ToGeodetic(decoded->state.poses.last->T_map_base.translation());
      }
      const std::vector<pipeline::SourceRun>& sources = decoded->state.sources;
      PublishPose(RobotPose{checkpoint.robot_id, map->info().map_id, decoded->seq, decoded->timestamp_s,
                            *decoded->state.poses.last, geodetic, sources.empty() ? "" : sources.back().source});
    }
    {
      std::lock_guard lock(q->checkpoints_mutex);
      q->checkpoints[checkpoint.robot_id].sources = decoded->state.sources;
    }
    (*robot)->Restore(std::move(decoded->state));
  }
}

int CommitThreadsFor(int configured, int hardware_threads, int busy_stages) {
  return std::max(1, std::min(configured, hardware_threads - std::max(0, busy_stages)));
}

namespace {

// Counts a running stage for its lifetime.
class BusyStage {
 public:
  explicit BusyStage(std::atomic<int>& busy) : busy_(busy) { busy_.fetch_add(1); }
  ~BusyStage() { busy_.fetch_sub(1); }
  BusyStage(const BusyStage&) = delete;
  BusyStage& operator=(const BusyStage&) = delete;

 private:
  std::atomic<int>& busy_;
};

}  // namespace

StatusOr<pipeline::PreparedFrame> IngestHub::TimedPrepare(MapQueue& q, pipeline::RobotPipeline& robot,
                                                          const pipeline::IngestFrame& frame,
                                                          const pipeline::MapAnswers* replayed) {
  const BusyStage busy(busy_stages_);
  const Clock::time_point started = Clock::now();
  StatusOr<pipeline::PreparedFrame> prepared = robot.Prepare(frame, replayed);
  if (prepared.ok()) q.metrics->estimate.Observe(SecondsBetween(started, Clock::now()));
  return prepared;
}

pipeline::FrameResult IngestHub::TimedCommit(MapQueue& q, storage::LogPosition position,
                                             pipeline::PreparedFrame prepared, const pipeline::IngestFrame& frame) {
  if (prepared.map_answers_to_keep) {
    // Before the frame is in the map, so that no flush releases its record before the note is
    // there (a flush's position is at most the last frame integrated). A note not kept only
    // means that a replay asks the map again.
    const std::string& map_id = q.map->info().map_id;
    const Status kept =
        runtime_.scan_log().PutNote(map_id, position, pipeline::EncodeMapAnswers(*prepared.map_answers_to_keep));
    if (!kept.ok()) spdlog::warn("map {}: the map's answers for log position {} not kept: {}", map_id, position, kept.ToString());
  }
  static const int kHardwareThreads = UsableCores();
  const int threads = CommitThreadsFor(options_.commit_threads, kHardwareThreads, busy_stages_.load());
  const BusyStage busy(busy_stages_);
  const Clock::time_point started = Clock::now();
  pipeline::FrameResult result =
      pipeline::CommitPreparedFrame(std::move(prepared), frame, q.map->map(), threads, options_.map_evidence.get());
  if (result.integrated) q.metrics->integrate.Observe(SecondsBetween(started, Clock::now()));
  return result;
}

std::shared_ptr<const localization::RoadClassifier> IngestHub::RoadClassifierLocked() {
  if (!road_classifier_tried_) {
    road_classifier_tried_ = true;
    if (options_.road_model_path.empty()) {
      spdlog::warn("no road classifier configured: frames without a pose are placed by odometry");
    } else if (auto loaded = localization::RoadClassifier::Load(options_.road_model_path); loaded.ok()) {
      road_classifier_ = std::make_shared<const localization::RoadClassifier>(std::move(*loaded));
    } else {
      spdlog::error("road classifier {}: {}; frames without a pose are placed by odometry",
                    options_.road_model_path, loaded.status().ToString());
    }
  }
  return road_classifier_;
}

void IngestHub::PublishPose(const RobotPose& pose) {
  std::vector<PoseListener> listeners;
  {
    std::lock_guard lock(poses_mutex_);
    std::deque<RobotPose>& history = poses_[pose.robot_id];
    history.push_back(pose);
    while (history.size() > options_.pose_history) history.pop_front();
    for (const auto& [id, l] : listeners_) listeners.push_back(l);
  }
  for (const PoseListener& l : listeners) l(pose);
}

StatusOr<RobotPose> IngestHub::GetPose(const std::string& robot_id, std::optional<double> timestamp_s) const {
  std::lock_guard lock(poses_mutex_);
  auto it = poses_.find(robot_id);
  if (it == poses_.end() || it->second.empty()) {
    return NotFoundError("robot_id: no pose of robot \"" + robot_id + "\" yet");
  }
  if (!timestamp_s) return it->second.back();
  for (auto p = it->second.rbegin(); p != it->second.rend(); ++p) {
    if (p->timestamp_s <= *timestamp_s) return *p;
  }
  return NotFoundError("timestamp_s: older than the kept pose history of robot \"" + robot_id + "\"");
}

std::vector<RobotPose> IngestHub::PoseHistory(const std::string& robot_id, size_t max_poses) const {
  std::lock_guard lock(poses_mutex_);
  auto it = poses_.find(robot_id);
  if (it == poses_.end()) return {};
  const size_t n = std::min(max_poses, it->second.size());
  return {it->second.end() - static_cast<std::ptrdiff_t>(n), it->second.end()};
}

uint64_t IngestHub::AddPoseListener(PoseListener listener) {
  std::lock_guard lock(poses_mutex_);
  const uint64_t id = next_listener_++;
  listeners_.emplace(id, std::move(listener));
  return id;
}

void IngestHub::RemovePoseListener(uint64_t id) {
  std::lock_guard lock(poses_mutex_);
  listeners_.erase(id);
}

}  // namespace mapserver
