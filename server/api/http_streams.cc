#include "server/api/http_streams.h"

#include <deque>
#include <functional>
#include <utility>
#include <vector>

#include "server/api/http_json.h"
#include "server/service/map_queries.h"
#include "server/ingest_hub.h"
#include "server/map_runtime.h"

namespace mapserver::api {
namespace {

using nlohmann::json;

// How often an idle event stream sends an SSE comment (which also tells a proxy the stream
// lives and finds a gone client) and looks for changes nobody announced [s].
constexpr double kKeepAliveS = 1.0;
constexpr char kKeepAlive[] = ": keep-alive\n\n";
constexpr char kOpened[] = ": stream open\n\n";
// Poses queued for a stream that does not keep up beyond this are dropped, oldest first (it is
// a live view).
constexpr size_t kMaxQueuedPoses = 1024;

StatusOr<std::string> BlockEvent(const v1::BlockChange& change) {
  auto cells = CellsToJson(change.cells());
  if (!cells.ok()) return cells.status();
  const json data = {
      {"key", {{"bx", change.key().bx()}, {"by", change.key().by()}, {"bz", change.key().bz()}}},
      {"version", change.version()},
      {"cell_size_m", change.cells().cell_size_m()},
      {"count", change.cells().count()},
      {"cells", std::move(*cells)},
  };
  return SseEvent("block", JsonText(data), change.version());
}

// A block event with its cells as the region answer's packed 32-byte records, base64
// (`format=binary`): about 43 bytes per cell instead of ~150 of JSON.
std::string PackedBlockEvent(const v1::BlockChange& change) {
  const json data = {
      {"key", {{"bx", change.key().bx()}, {"by", change.key().by()}, {"bz", change.key().bz()}}},
      {"version", change.version()},
      {"cell_size_m", change.cells().cell_size_m()},
      {"count", change.cells().count()},
      {"cells_base64", Base64Of(change.cells().data())},
  };
  return SseEvent("block", JsonText(data), change.version());
}

// A block event without its cells (`cells=false`): which block changed and its version, for
// clients that fetch what they show another way (the viewer's packed tiles). ~60 bytes instead of
// ~50 kB for a typical block of a KITTI scan.
std::string BlockKeyEvent(const mapping::BlockCoord& coord, uint64_t version) {
  const json data = {{"key", {{"bx", coord.x}, {"by", coord.y}, {"bz", coord.z}}}, {"version", version}};
  return SseEvent("block", JsonText(data), version);
}

class ChangeEvents final : public http::StreamBody {
 public:
  ChangeEvents(service::ChangeFeed feed, ChangeEventForm form, std::shared_ptr<void> ticket)
      : feed_(std::move(feed)), form_(form), ticket_(std::move(ticket)) {}
  ~ChangeEvents() override { Stop(); }

  void Start(std::function<void()> wake) override {
    std::lock_guard lock(mutex_);
    if (!stopped_) listener_ = feed_.map()->AddChangeListener(std::move(wake));
  }

  void Stop() override {
    std::lock_guard lock(mutex_);
    stopped_ = true;
    if (listener_ != 0) feed_.map()->RemoveChangeListener(listener_);
    listener_ = 0;
  }

  Next Produce(std::string* out, size_t max_bytes) override {
    if (!opened_) {
      *out += kOpened;
      opened_ = true;
    }
    while (true) {
      while (next_ < pending_.size()) {
        if (out->size() >= max_bytes) return Next::kMore;
        const auto [coord, version] = pending_[next_++];
        if (Status s = AppendEvent(coord, version, out); !s.ok()) {
          *out += SseEvent("error", ErrorJsonText(s));
          return Next::kEnd;
        }
      }
      pending_.clear();
      next_ = 0;
      if (Status ended = feed_.Ended(); !ended.ok()) {
        if (ended.code() != StatusCode::kCancelled) *out += SseEvent("error", ErrorJsonText(ended));
        return Next::kEnd;  // a shutdown ends the stream without an error event
      }
      pending_ = feed_.TakeChanges();
      if (pending_.empty()) return Next::kWait;
    }
  }

  std::string KeepAlive() const override { return kKeepAlive; }
  double keep_alive_s() const override { return kKeepAliveS; }

 private:
  Status AppendEvent(const mapping::BlockCoord& coord, uint64_t version, std::string* out) const {
    switch (form_) {
      case ChangeEventForm::kKeysOnly:
        *out += BlockKeyEvent(coord, version);
        return Status::Ok();
      case ChangeEventForm::kPackedCells:
        *out += PackedBlockEvent(service::ReadBlockChange(*feed_.map(), coord));
        return Status::Ok();
      case ChangeEventForm::kJsonCells:
        break;
    }
    auto event = BlockEvent(service::ReadBlockChange(*feed_.map(), coord));
    if (!event.ok()) return event.status();
    *out += *event;
    return Status::Ok();
  }

  service::ChangeFeed feed_;
  const ChangeEventForm form_;
  const std::shared_ptr<void> ticket_;
  // Produce only (one call at a time).
  bool opened_ = false;
  std::vector<service::BlockVersion> pending_;
  size_t next_ = 0;
  // Start / Stop.
  std::mutex mutex_;
  uint64_t listener_ = 0;  // guarded by mutex_
  bool stopped_ = false;   // guarded by mutex_
};

class PoseEvents final : public http::StreamBody {
 public:
  PoseEvents(std::shared_ptr<MapHandle> map, const MapRuntime& runtime, IngestHub& hub, std::shared_ptr<void> ticket)
      : map_(std::move(map)), runtime_(runtime), hub_(hub), ticket_(std::move(ticket)), queue_(std::make_shared<Queue>()) {}
  ~PoseEvents() override { Stop(); }

  void Start(std::function<void()> wake) override {
    std::lock_guard lock(mutex_);
    if (stopped_) return;
    {
      std::lock_guard queue_lock(queue_->mutex);
      queue_->wake = std::move(wake);
    }
    // The listener may run just after removal: it holds the queue, not this stream.
    listener_ = hub_.AddPoseListener([queue = queue_, map_id = map_->info().map_id](const RobotPose& pose) {
      if (pose.map_id != map_id) return;
      std::function<void()> notify;
      {
        std::lock_guard queued(queue->mutex);
        if (queue->poses.size() >= kMaxQueuedPoses) queue->poses.pop_front();
        queue->poses.push_back(pose);
        notify = queue->wake;
      }
      if (notify) notify();
    });
  }

  void Stop() override {
    std::lock_guard lock(mutex_);
    stopped_ = true;
    if (listener_ != 0) hub_.RemovePoseListener(listener_);
    listener_ = 0;
  }

  Next Produce(std::string* out, size_t max_bytes) override {
    if (!opened_) {
      opened_ = true;
      *out += kOpened;
      // The latest pose of each robot of the map opens the stream.
      const std::string& map_id = map_->info().map_id;
      if (auto robots = runtime_.ListRobots(map_id); robots.ok()) {
        for (const RobotStatus& robot : *robots) {
          auto pose = hub_.GetPose(robot.registration.robot_id, std::nullopt);
          if (pose.ok() && pose->map_id == map_id) *out += SseEvent("pose", JsonText(ToJson(PoseToProto(*pose))));
        }
      }
    }
    std::deque<RobotPose> batch;
    {
      std::lock_guard lock(queue_->mutex);
      batch.swap(queue_->poses);
    }
    for (const RobotPose& pose : batch) *out += SseEvent("pose", JsonText(ToJson(PoseToProto(pose))));
    if (runtime_.shutting_down() || map_->deleted()) return Next::kEnd;
    return out->size() >= max_bytes ? Next::kMore : Next::kWait;
  }

  std::string KeepAlive() const override { return kKeepAlive; }
  double keep_alive_s() const override { return kKeepAliveS; }

 private:
  struct Queue {
    std::mutex mutex;
    std::deque<RobotPose> poses;   // guarded by mutex
    std::function<void()> wake;    // guarded by mutex
  };
  const std::shared_ptr<MapHandle> map_;
  const MapRuntime& runtime_;
  IngestHub& hub_;
  const std::shared_ptr<void> ticket_;
  const std::shared_ptr<Queue> queue_;
  bool opened_ = false;  // Produce only
  std::mutex mutex_;
  uint64_t listener_ = 0;  // guarded by mutex_
  bool stopped_ = false;   // guarded by mutex_
};

}  // namespace

StatusOr<std::shared_ptr<void>> StreamQuota::Acquire(const std::string& token) {
  std::lock_guard lock(mutex_);
  if (total_ >= max_total_) {
    return ResourceExhaustedError("the server holds its limit of " + std::to_string(max_total_) +
                                  " event streams (http.max_streams); try again later");
  }
  size_t& mine = per_token_[token];
  if (mine >= max_per_token_) {
    return ResourceExhaustedError("authorization: this token already holds " + std::to_string(mine) +
                                  " event streams, the limit per token (http.max_streams_per_token)");
  }
  ++mine;
  ++total_;
  std::weak_ptr<StreamQuota> weak = weak_from_this();
  return std::shared_ptr<void>(nullptr, [weak, token](void*) {
    if (auto quota = weak.lock()) quota->Release(token);
  });
}

void StreamQuota::Release(const std::string& token) {
  std::lock_guard lock(mutex_);
  --total_;
  if (auto it = per_token_.find(token); it != per_token_.end() && --it->second == 0) per_token_.erase(it);
}

std::shared_ptr<http::StreamBody> MakeChangeEvents(service::ChangeFeed feed, ChangeEventForm form,
                                                   std::shared_ptr<void> ticket) {
  return std::make_shared<ChangeEvents>(std::move(feed), form, std::move(ticket));
}

std::shared_ptr<http::StreamBody> MakePoseEvents(std::shared_ptr<MapHandle> map, const MapRuntime& runtime,
                                                 IngestHub& hub, std::shared_ptr<void> ticket) {
  return std::make_shared<PoseEvents>(std::move(map), runtime, hub, std::move(ticket));
}

}  // namespace mapserver::api
