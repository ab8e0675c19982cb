#include "server/service/ingest_session.h"

#include <algorithm>
#include <atomic>
#include <thread>
#include <utility>

#include "server/pipeline/ingest_frame.h"

namespace mapserver::service {

FrameRateLimiter::FrameRateLimiter(double frames_per_s)
    : frames_per_s_(frames_per_s), tokens_(std::max(1.0, frames_per_s)), last_(Clock::now()) {}

bool FrameRateLimiter::WaitForToken(const std::function<bool()>& give_up) {
  const double burst = std::max(1.0, frames_per_s_);
  bool waited = false;
  while (true) {
    const Clock::time_point now = Clock::now();
    tokens_ = std::min(burst, tokens_ + std::chrono::duration<double>(now - last_).count() * frames_per_s_);
    last_ = now;
    if (tokens_ >= 1.0) {
      tokens_ -= 1.0;
      return waited;
    }
    if (give_up()) return waited;
    waited = true;
    const double wait_s = std::min(0.1, (1.0 - tokens_) / frames_per_s_);
    std::this_thread::sleep_for(std::chrono::duration<double>(wait_s));
  }
}

// A rotated token, a revocation or a new registration ends the session: its next frame is not
// taken, and a robot that sends nothing within kIdleSessionEndDelay is cancelled. The runtime
// calls the ender on the rotating caller's thread, which may race the session's end: the ender
// holds this state, not the session.
struct IngestSession::TokenEnd {
  std::atomic<bool> ended{false};
  std::mutex mutex;
  std::function<void()> cancel;  // guarded by mutex; empty once the session closed
};

StatusOr<std::unique_ptr<IngestSession>> IngestSession::Open(MapRuntime& runtime, IngestHub& hub,
                                                             const IngestLimits& limits, const std::string& map_id,
                                                             const std::string& robot_id) {
  MAPSERVER_RETURN_IF_ERROR(ValidateEntityId("session_start.robot_id", robot_id));
  StatusOr<std::shared_ptr<MapHandle>> map = runtime.FindMap(map_id);
  if (!map.ok()) return map.status();
  if (StatusOr<RobotRegistration> robot = runtime.FindRobot(map_id, robot_id); !robot.ok()) {
    return NotFoundError("session_start.robot_id: robot \"" + robot_id + "\" is not registered on map \"" + map_id +
                         "\" (AdminService.RegisterRobot)");
  }
  // Frames this robot was told were durable and that a damaged log lost: it hears so once.
  if (std::optional<MapRuntime::LostFrames> lost = runtime.TakeLostFrames(map_id, robot_id)) {
    return DataLossError(lost->Describe() +
                         ": the server's log was damaged before its last start; send them again if you still "
                         "hold them: the next session is accepted with last_durable_seq " +
                         std::to_string(lost->durable_seq));
  }
  StatusOr<std::optional<uint64_t>> last = runtime.scan_log().LastFor(map_id, robot_id);
  if (!last.ok()) return last.status();
  MAPSERVER_RETURN_IF_ERROR(hub.PrepareMap(*map));
  SessionTerms terms;
  terms.last_durable_seq = last->value_or(0);
  terms.limits = limits;
  terms.map_origin = (*map)->origin();
  return std::unique_ptr<IngestSession>(
      new IngestSession(runtime, hub, limits, std::move(*map), robot_id, std::move(terms)));
}

IngestSession::IngestSession(MapRuntime& runtime, IngestHub& hub, const IngestLimits& limits,
                             std::shared_ptr<MapHandle> map, std::string robot_id, SessionTerms terms)
    : runtime_(runtime),
      hub_(hub),
      limits_(limits),
      map_(std::move(map)),
      map_id_(map_->info().map_id),
      robot_id_(std::move(robot_id)),
      terms_(std::move(terms)),
      rate_(limits.max_frames_per_s),
      token_end_(std::make_shared<TokenEnd>()) {}

IngestSession::~IngestSession() { static_cast<void>(Close()); }  // the transport took the status if it wanted it

void IngestSession::Start(SessionSink sink) {
  if (started_) return;
  started_ = true;
  sink_ = std::make_shared<SessionSink>(std::move(sink));
  runtime_.SetRobotConnected(map_id_, robot_id_, true);
  {
    std::lock_guard lock(token_end_->mutex);
    token_end_->cancel = sink_->cancel;
  }
  ender_id_ = runtime_.AddSessionEnder(map_id_, robot_id_, [end = token_end_] {
    end->ended = true;
    std::thread([end] {
      std::this_thread::sleep_for(kIdleSessionEndDelay);
      std::lock_guard lock(end->mutex);
      if (end->cancel) end->cancel();
    }).detach();
  });
  // Shared with the listener, which an integrator may still be calling after its removal.
  listener_id_ = hub_.AddPoseListener([sink = sink_, robot_id = robot_id_, map_id = map_id_](const RobotPose& pose) {
    if (pose.robot_id == robot_id && pose.map_id == map_id && sink->pose) sink->pose(pose);
  });
}

bool IngestSession::TokenEnded() const { return token_end_->ended.load(); }

bool IngestSession::Over() const { return TokenEnded() || runtime_.shutting_down(); }

void IngestSession::WaitForTurn(const std::function<bool()>& give_up) {
  const auto stop = [&] { return give_up() || Over(); };
  hub_.WaitForRoom(map_id_, stop);
  rate_.WaitForToken(stop);
}

void IngestSession::Ack(const FrameAck& ack) const {
  if (sink_ != nullptr && sink_->ack) sink_->ack(ack);
}

void IngestSession::AppendAnswered() {
  // Notified under the lock: once it is released, Close may return and the session go.
  std::lock_guard lock(appends_mutex_);
  --appends_in_flight_;
  appends_done_.notify_all();
}

void IngestSession::Submit(const v1::ScanFrame& frame) {
  const uint64_t seq = frame.seq();
  // A frame of this session was not stored (a storage error, e.g. a JetStream timeout): the
  // frames after it wait until it is. Stored, they would leave a hole in the robot's seqs that
  // the log then keeps as skipped, so the refused frame could never be stored when sent again.
  if (const uint64_t unstored = first_unstored_seq_.load(); unstored != 0 && seq > unstored) {
    Ack({seq, false, false,
         "not stored: frame seq " + std::to_string(unstored) + " of this session was not stored; send again from it"});
    return;
  }
  StatusOr<pipeline::IngestFrame> decoded =
      pipeline::DecodeScanFrame(frame, pipeline::FrameLimits{limits_.max_points_per_frame});
  if (!decoded.ok()) {
    Ack({seq, false, false, decoded.status().message()});
    return;
  }
  // A map without an origin takes the first GNSS fix (stored before the frame is acked).
  if (decoded->gnss && !map_->origin()) {
    const pipeline::GnssFix& fix = *decoded->gnss;
    if (auto adopted = runtime_.AdoptOrigin(*map_, {fix.lat_deg, fix.lon_deg, fix.alt_m}); !adopted.ok()) {
      Ack({seq, false, false, "not stored: " + adopted.status().ToString()});
      return;
    }
  }
  // The log keeps the wire bytes; the integrator gets the frame decoded once, here.
  std::string bytes = frame.SerializeAsString();
  auto shared_frame = std::make_shared<const pipeline::IngestFrame>(std::move(*decoded));
  {
    std::lock_guard lock(appends_mutex_);
    ++appends_in_flight_;
  }
  runtime_.scan_log().Append(
      map_id_, storage::FrameId{robot_id_, seq}, std::move(bytes),
      [this, shared_frame, seq](StatusOr<storage::AppendResult> r) {
        if (r.ok()) {
          uint64_t stored = seq;
          first_unstored_seq_.compare_exchange_strong(stored, 0);  // the refused frame came again
          if (!r->duplicate) hub_.Enqueue(map_, r->position, robot_id_, shared_frame);
          Ack({seq, true, r->duplicate, ""});
        } else if (r.status().code() == StatusCode::kInvalidArgument) {
          Ack({seq, false, false, r.status().message()});  // names the field (seq)
        } else {
          uint64_t lowest = first_unstored_seq_.load();
          while ((lowest == 0 || seq < lowest) && !first_unstored_seq_.compare_exchange_weak(lowest, seq)) {
          }
          Ack({seq, false, false, "not stored: " + r.status().ToString()});
        }
        AppendAnswered();  // last: Close may destroy the session right after
      });
}

Status IngestSession::Close() {
  if (closed_) return close_status_;
  closed_ = true;
  {
    // Every append answered (the callbacks use this session).
    std::unique_lock lock(appends_mutex_);
    appends_done_.wait(lock, [&] { return appends_in_flight_ == 0; });
  }
  if (started_) {
    hub_.RemovePoseListener(listener_id_);
    runtime_.RemoveSessionEnder(ender_id_);
    {
      std::lock_guard lock(token_end_->mutex);
      token_end_->cancel = nullptr;
    }
    runtime_.SetRobotConnected(map_id_, robot_id_, false);
  }
  if (TokenEnded()) {
    close_status_ = Status(StatusCode::kUnauthenticated, "authorization: the token of robot \"" + robot_id_ +
                                                              "\" was rotated or revoked while it streamed");
  }
  return close_status_;
}

}  // namespace mapserver::service
