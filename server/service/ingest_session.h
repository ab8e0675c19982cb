// One robot's ingest session (DESIGN §2), without a transport: gRPC IngestService is its one
// transport today; it decodes the stream's messages, calls this and encodes what comes back.
//
// What a session does:
// - Open: the robot must be registered on the map (NOT_FOUND naming session_start.robot_id);
//   frames a damaged log lost are reported once (DATA_LOSS); the terms tell the robot where to
//   resume (last durable seq), the limits, and the map's origin when it has one.
// - Start: the robot shows as connected; its poses come to the sink; a rotated or revoked token
//   ends the session (see TokenEnded).
// - WaitForTurn before every frame: the map's queue has room (IngestHub) and the robot is under
//   limits.max_frames_per_s (a token bucket of one second's worth of frames).
// - Submit: a frame is validated (a rejection naming the field, and the session goes on); a map
//   without an origin takes the first GNSS fix (stored before the frame is acknowledged); the
//   frame is appended to the map's durable scan log and acknowledged only then (durable, or
//   duplicate when (robot, seq) was already stored); new frames go to the map's integrator.
// - Close: waits for every append to be answered, then the robot shows as disconnected.
//
// Thread-safety: Open, Start, WaitForTurn, Submit and Close from one (the transport's) thread; the
// sink is called from the scan log's callback thread and the integrators as well.
#pragma once

#include <chrono>
#include <atomic>
#include <condition_variable>
#include <cstdint>
#include <functional>
#include <memory>
#include <mutex>
#include <optional>
#include <string>

#include "common/status.h"
#include "mapserver/v1/ingest.pb.h"
#include "server/ingest_hub.h"
#include "server/map_runtime.h"

namespace mapserver::service {

namespace v1 = ::mapserver::v1;

// What the server enforces, also told to the robot when its session is accepted.
struct IngestLimits {
  uint32_t max_points_per_frame = 500000;
  double max_frames_per_s = 30.0;
  // The transport's receive limit (config grpc.max_message_bytes), told to robots so that they
  // refuse a too large frame before sending it.
  uint64_t max_message_bytes = uint64_t{64} * 1024 * 1024;
};

// A rotated or revoked robot that sends nothing for this long is cancelled (SessionSink::cancel).
inline constexpr auto kIdleSessionEndDelay = std::chrono::seconds(2);

// A token bucket: `frames_per_s` tokens per second, at most one second's worth (>= 1) saved.
// Thread-safety: one session thread.
class FrameRateLimiter {
 public:
  explicit FrameRateLimiter(double frames_per_s);
  // Takes a token, sleeping until there is one (or `give_up()`, checked at least every 100 ms).
  // True when it had to wait.
  bool WaitForToken(const std::function<bool()>& give_up);

 private:
  using Clock = std::chrono::steady_clock;
  const double frames_per_s_;
  double tokens_;
  Clock::time_point last_;
};

// The answer to one frame.
struct FrameAck {
  uint64_t seq = 0;
  bool durable = false;    // stored (or, with `duplicate`, stored before)
  bool duplicate = false;
  std::string rejection;   // why it was not taken ("" when durable): the field, or "not stored: ..."
};

// What the robot hears when its session is accepted.
struct SessionTerms {
  uint64_t last_durable_seq = 0;  // 0: none yet
  IngestLimits limits;
  // Where the robot's GNSS/INS poses are converted into ENU; absent while the map has none (the
  // robot converts at its first fix, which the map then adopts).
  std::optional<GeodeticOrigin> map_origin;
};

// How a session talks back to its transport. `ack` and `pose` are called from the scan log's
// callback thread and the integrators and must not block; `cancel` at most once, from a
// thread of its own, and never after Close returned.
struct SessionSink {
  std::function<void(const FrameAck&)> ack;
  std::function<void(const RobotPose&)> pose;
  // The robot's token was rotated or revoked and it sent nothing for kIdleSessionEndDelay: the
  // transport ends its stream (the robot hears CANCELLED, then UNAUTHENTICATED when it comes back
  // with the old token).
  std::function<void()> cancel;
};

class IngestSession {
 public:
  // The session of `robot_id` on `map_id`. Errors: INVALID_ARGUMENT naming session_start.robot_id,
  // NOT_FOUND naming the map or the robot (not registered there), DATA_LOSS for frames a damaged
  // log lost (once; the next session is accepted), the scan log's and the hub's.
  // `runtime` and `hub` must outlive the session.
  static StatusOr<std::unique_ptr<IngestSession>> Open(MapRuntime& runtime, IngestHub& hub, const IngestLimits& limits,
                                                       const std::string& map_id, const std::string& robot_id);
  ~IngestSession();  // Close()s
  IngestSession(const IngestSession&) = delete;
  IngestSession& operator=(const IngestSession&) = delete;

  const SessionTerms& terms() const { return terms_; }

  // The robot shows as connected; acks, poses and a token's end go to `sink` from now on.
  void Start(SessionSink sink);

  // True once the session should take no further frame: the robot's token was rotated or revoked
  // (TokenEnded) or the server shuts down.
  bool Over() const;
  bool TokenEnded() const;

  // Waits until the map has room and the robot is under its frame rate, or `give_up()` or Over().
  void WaitForTurn(const std::function<bool()>& give_up);

  // Takes one frame (see the file comment); its FrameAck comes to the sink, at once for a
  // rejection, when the scan log answers otherwise.
  void Submit(const v1::ScanFrame& frame);

  // Waits until every append is answered; the robot shows as disconnected. OK, or
  // UNAUTHENTICATED when the robot's token was rotated or revoked while it streamed. Idempotent.
  Status Close();

 private:
  struct TokenEnd;
  IngestSession(MapRuntime& runtime, IngestHub& hub, const IngestLimits& limits, std::shared_ptr<MapHandle> map,
                std::string robot_id, SessionTerms terms);
  void Ack(const FrameAck& ack) const;
  void AppendAnswered();

  MapRuntime& runtime_;
  IngestHub& hub_;
  const IngestLimits limits_;
  const std::shared_ptr<MapHandle> map_;
  const std::string map_id_;
  const std::string robot_id_;
  const SessionTerms terms_;
  FrameRateLimiter rate_;
  std::shared_ptr<SessionSink> sink_;   // set by Start; shared with the callbacks
  std::shared_ptr<TokenEnd> token_end_;  // shared with the runtime's session ender
  bool started_ = false;
  bool closed_ = false;
  Status close_status_ = Status::Ok();  // what Close returned
  uint64_t ender_id_ = 0;
  uint64_t listener_id_ = 0;

  std::mutex appends_mutex_;
  std::condition_variable appends_done_;
  size_t appends_in_flight_ = 0;  // guarded by appends_mutex_
  // The lowest seq of this session whose append failed on a storage error (0: none): later
  // frames are refused, not appended, until it is stored (see Submit).
  std::atomic<uint64_t> first_unstored_seq_{0};
};

}  // namespace mapserver::service
