#include "server/api/http_streams.h"

#include <deque>
#include <functional>
#include <utility>
#include <vector>

#include "server/api/http_json.h"
#include "server/service/map_queries.h"
#include "server/service/pose_feed.h"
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

// A map's poses (service::PoseFeed) as server-sent events.
class PoseEvents final : public http::StreamBody {
 public:
  PoseEvents(std::shared_ptr<MapHandle> map, std::unique_ptr<service::PoseFeed> feed, std::shared_ptr<void> ticket)
      : map_(std::move(map)), feed_(std::move(feed)), ticket_(std::move(ticket)) {}

  void Start(std::function<void()> wake) override { feed_->SetWake(std::move(wake)); }
  void Stop() override { feed_->SetWake(nullptr); }

  Next Produce(std::string* out, size_t max_bytes) override {
    if (!opened_) {
      opened_ = true;
      *out += kOpened;
    }
    for (const RobotPose& pose : feed_->TakePoses()) *out += SseEvent("pose", JsonText(ToJson(PoseToProto(pose))));
    if (!feed_->Ended().ok() || map_->deleted()) return Next::kEnd;
    return out->size() >= max_bytes ? Next::kMore : Next::kWait;
  }

  std::string KeepAlive() const override { return kKeepAlive; }
  double keep_alive_s() const override { return kKeepAliveS; }

 private:
  const std::shared_ptr<MapHandle> map_;
  const std::unique_ptr<service::PoseFeed> feed_;
  const std::shared_ptr<void> ticket_;
  bool opened_ = false;  // Produce only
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
  // The latest pose of each robot of the map opens the stream.
  const std::string map_id = map->info().map_id;
  std::vector<std::string> robots;
  if (auto registered = runtime.ListRobots(map_id); registered.ok()) {
    for (const RobotStatus& robot : *registered) robots.push_back(robot.registration.robot_id);
  }
  auto feed = std::make_unique<service::PoseFeed>(
      hub, runtime, [map_id](const RobotPose& pose) { return pose.map_id == map_id; }, std::move(robots));
  return std::make_shared<PoseEvents>(std::move(map), std::move(feed), std::move(ticket));
}

}  // namespace mapserver::api
