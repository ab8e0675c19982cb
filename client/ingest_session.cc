#include "proto/convert.h"
#include "client/ingest_session.h"

#include <grpcpp/channel.h>
#include <grpcpp/client_context.h>

#include <algorithm>
#include <bit>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <condition_variable>
#include <deque>
#include <limits>
#include <mutex>
#include <random>
#include <thread>
#include <utility>

#include "client/grpc_status.h"
#include "common/packed_probabilities.h"
#include "common/point_codec.h"
#include "client/map_client_impl.h"
#include "client/reconnect_backoff.h"

namespace mapserver::client {
namespace {

using Clock = std::chrono::steady_clock;
using Stream = grpc::ClientReaderWriter<v1::IngestRequest, v1::IngestResponse>;

std::chrono::steady_clock::duration Seconds(double seconds) {
  return std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(seconds));
}

// ScanFrame.rings: little-endian uint16 per point.
std::string PackRings(const std::vector<uint16_t>& ring) {
  std::string bytes;
  bytes.reserve(ring.size() * 2);
  for (uint16_t r : ring) {
    bytes.push_back(static_cast<char>(r & 0xffu));
    bytes.push_back(static_cast<char>(r >> 8));
  }
  return bytes;
}

// Errors: those of EncodePoints (common/point_codec.h), naming the frame.
StatusOr<std::shared_ptr<const v1::IngestRequest>> EncodeFrame(const IngestFrame& frame,
                                                               const PointEncoding& point_encoding) {
  StatusOr<EncodedPoints> points = EncodePoints(frame.scan.points_sensor, point_encoding);
  if (!points.ok()) {
    return Status(points.status().code(), "frame seq " + std::to_string(frame.seq) + ": " + points.status().message());
  }
  auto request = std::make_shared<v1::IngestRequest>();
  v1::ScanFrame* out = request->mutable_frame();
  out->set_seq(frame.seq);
  out->set_timestamp_s(frame.scan.timestamp_s);
  out->set_point_count(static_cast<uint32_t>(frame.scan.points_sensor.size()));
  // The enums' numbers are the proto's (static_assert in server/pipeline/ingest_frame.cc).
  out->set_point_encoding(static_cast<v1::PointEncoding>(static_cast<int>(points->layout)));
  out->set_points_compression(static_cast<v1::PointCompression>(static_cast<int>(points->compression)));
  out->set_point_step_m(points->point_step_m);
  out->set_intensity_step(points->intensity_step);
  out->set_points(std::move(points->bytes));
  if (frame.scan.has_ring()) out->set_rings(PackRings(frame.scan.ring));
  *out->mutable_t_odom_base() = proto::TransformToProto(frame.T_odom_base);
  *out->mutable_t_base_sensor() = proto::TransformToProto(frame.T_base_sensor);
  if (frame.T_map_sensor) *out->mutable_t_map_sensor() = proto::TransformToProto(*frame.T_map_sensor);
  if (frame.gnss) {
    out->mutable_gnss()->set_lat_deg(frame.gnss->position.lat_deg);
    out->mutable_gnss()->set_lon_deg(frame.gnss->position.lon_deg);
    out->mutable_gnss()->set_alt_m(frame.gnss->position.alt_m);
    out->mutable_gnss()->set_horizontal_stddev_m(frame.gnss->horizontal_stddev_m);
  }
  out->set_sensor_id(frame.scan.sensor_id);
  if (!frame.probabilities.empty()) {
    out->set_probabilities(PackProbabilities(frame.probabilities));
    out->set_probabilities_source(frame.probabilities_source);
  }
  return std::shared_ptr<const v1::IngestRequest>(std::move(request));
}

// Failures after which the same request may succeed on a new stream: the server went away
// (UNAVAILABLE, or CANCELLED when it cancelled our call while shutting down), stalled, or broke
// in transit. Everything else (bad token, unknown robot or map, protocol errors, lost frames,
// too large messages) would fail again, so the session ends at once.
bool IsRetryable(StatusCode code) {
  return code == StatusCode::kUnavailable || code == StatusCode::kAborted ||
         code == StatusCode::kDeadlineExceeded || code == StatusCode::kInternal ||
         code == StatusCode::kUnknown || code == StatusCode::kCancelled;
}

ReconnectPolicy PolicyOf(const IngestOptions& options) {
  ReconnectPolicy policy;
  policy.first_delay_s = options.reconnect_delay_s;
  policy.max_delay_s = options.reconnect_max_delay_s;
  policy.jitter = options.reconnect_jitter;
  policy.total_s = options.reconnect_total_s;
  return policy;
}

std::string FormatSeconds(double seconds) {
  char text[32];
  std::snprintf(text, sizeof(text), "%.1f", seconds);
  return text;
}

struct PendingFrame {
  uint64_t seq = 0;
  uint32_t point_count = 0;
  std::shared_ptr<const v1::IngestRequest> request;
};

}  // namespace

struct IngestSession::State {
  const MapClient::Impl* client = nullptr;
  IngestOptions options;

  // The current stream. Replaced only by the sending thread while no reader runs.
  std::unique_ptr<grpc::ClientContext> context;
  std::unique_ptr<Stream> stream;
  std::thread reader;
  bool stream_finished = false;  // Finish() called on `stream`
  bool finished = false;         // IngestSession::Finish ran
  Status failed;                 // set when the session gave up; every later call returns it

  uint64_t last_durable_at_open = 0;
  uint64_t last_seq_sent = 0;

  mutable std::mutex mutex;
  std::condition_variable changed;
  // All fields below are guarded by mutex.
  std::deque<PendingFrame> unacked;  // in seq order
  bool accepted = false;
  uint64_t accepted_last_durable = 0;
  // From the latest SessionAccepted.
  uint32_t max_points_per_frame = 0;
  uint64_t max_message_bytes = 0;
  double max_frames_per_s = 0.0;
  std::optional<Geodetic> map_origin;
  bool stream_ended = false;  // the reader saw the end of the stream
  Clock::time_point last_ack_time = Clock::now();
  IngestProgress progress;
  std::vector<FrameRejection> rejections;
  std::optional<Pose> latest_pose;

  // ---- reader thread ----

  void ReadLoop() {
    v1::IngestResponse response;
    while (stream->Read(&response)) {
      if (response.has_pose()) {
        Pose pose = PoseFromProto(response.pose());
        {
          std::lock_guard lock(mutex);
          latest_pose = pose;
        }
        if (options.on_pose) options.on_pose(pose);
        continue;
      }
      std::lock_guard lock(mutex);
      if (response.has_session_accepted()) {
        const v1::SessionAccepted& session = response.session_accepted();
        accepted = true;
        accepted_last_durable = session.last_durable_seq();
        max_points_per_frame = session.max_points_per_frame();
        max_message_bytes = session.max_message_bytes();
        max_frames_per_s = session.max_frames_per_s();
        map_origin.reset();
        if (session.has_map_origin()) {
          map_origin = Geodetic{session.map_origin().lat_deg(), session.map_origin().lon_deg(),
                                session.map_origin().alt_m()};
        }
      } else if (response.has_ack()) {
        HandleAckLocked(response.ack());
      }
      changed.notify_all();
    }
    std::lock_guard lock(mutex);
    stream_ended = true;
    changed.notify_all();
  }

  void HandleAckLocked(const v1::Ack& ack) {
    const auto it = std::find_if(unacked.begin(), unacked.end(),
                                 [&](const PendingFrame& f) { return f.seq == ack.seq(); });
    // An ack of a frame no longer waiting (already covered by last_durable_seq) changes nothing.
    if (it == unacked.end()) return;
    last_ack_time = Clock::now();
    if (ack.durable()) {
      ++progress.frames_acked;
      progress.points_acked += it->point_count;
      if (ack.duplicate()) ++progress.frames_duplicate;
      progress.last_durable_seq = std::max(progress.last_durable_seq, ack.seq());
    } else {
      ++progress.frames_rejected;
      rejections.push_back({ack.seq(), ack.rejection()});
    }
    unacked.erase(it);
    if (options.on_ack) options.on_ack(ack.seq(), ack.durable());
  }

  // ---- sending thread ----

  // Opens a new stream and waits for SessionAccepted; then drops the kept frames it covers
  // and resends the others.
  Status StartStream(bool resume) {
    // A channel whose connection failed may, depending on the gRPC version, wait out its own
    // backoff (1 s growing to 2 minutes) before it connects again and fail calls meanwhile; the
    // session's backoff is what decides when to try (a no-op while connected).
    grpc::experimental::ChannelResetConnectionBackoff(client->channel.get());
    context = std::make_unique<grpc::ClientContext>();
    client->AddToken(context.get());
    stream = client->ingest->Ingest(context.get());
    stream_finished = false;
    {
      std::lock_guard lock(mutex);
      accepted = false;
      stream_ended = false;
    }
    v1::IngestRequest start;
    start.mutable_session_start()->set_robot_id(options.robot_id);
    start.mutable_session_start()->set_map_id(options.map_id);
    start.mutable_session_start()->set_resume(resume);
    const bool start_written = stream->Write(start);
    reader = std::thread([this] { ReadLoop(); });
    if (!start_written) return CloseStream("sending session_start");

    std::unique_lock lock(mutex);
    const bool answered = changed.wait_for(lock, Seconds(client->options.timeout_s),
                                           [&] { return accepted || stream_ended; });
    if (!accepted) {
      lock.unlock();
      if (!answered) {
        context->TryCancel();
        (void)CloseStream("");
        return {StatusCode::kDeadlineExceeded,
                "ingest: no session_accepted within " + std::to_string(client->options.timeout_s) +
                    " s"};
      }
      return CloseStream("waiting for session_accepted");
    }
    return ResendAfterLocked(accepted_last_durable, &lock);
  }

  Status ResendAfterLocked(uint64_t last_durable, std::unique_lock<std::mutex>* lock) {
    progress.last_durable_seq = std::max(progress.last_durable_seq, last_durable);
    while (!unacked.empty() && unacked.front().seq <= last_durable) {
      ++progress.frames_acked;
      progress.points_acked += unacked.front().point_count;
      unacked.pop_front();
    }
    last_ack_time = Clock::now();
    std::vector<std::shared_ptr<const v1::IngestRequest>> resend;
    for (const PendingFrame& f : unacked) resend.push_back(f.request);
    progress.frames_sent += resend.size();
    progress.frames_resent += resend.size();
    changed.notify_all();
    lock->unlock();
    for (const auto& request : resend) {
      if (!stream->Write(*request)) return CloseStream("resending frames");
    }
    return Status::Ok();
  }

  // Ends the current stream (the reader must see its end: the server closed it, or we
  // cancelled it) and returns why it ended; `doing` names what failed for the message.
  Status CloseStream(const std::string& doing) {
    if (reader.joinable()) reader.join();
    const grpc::Status status = stream->Finish();
    stream_finished = true;
    Status result = FromGrpcStatus(status);
    if (result.ok()) {
      result = UnavailableError("ingest: the server closed the stream" +
                                (doing.empty() ? std::string() : " while " + doing));
    }
    return result;
  }

  // The stream broke (or stalled): reconnect with resume and resend, or give up.
  Status Recover() {
    failed = RecoverOnce();
    return failed;
  }

  Status RecoverOnce() {
    bool ended = false;
    {
      // After a failed write the reader sees the end (and the server's reason) a moment later.
      std::unique_lock lock(mutex);
      ended = changed.wait_for(lock, std::chrono::seconds(1), [&] { return stream_ended; });
    }
    Status cause;
    if (ended) {
      cause = CloseStream("");  // the server's reason
    } else {
      // Stalled (no ack for ack_timeout_s) or a failed write: end it ourselves.
      context->TryCancel();
      (void)CloseStream("");
      cause = UnavailableError("ingest: no ack for " + std::to_string(options.ack_timeout_s) +
                               " s or the stream failed");
    }
    const int max_attempts = options.max_reconnects.value_or(std::numeric_limits<int>::max());
    if (!IsRetryable(cause.code()) || max_attempts <= 0 || options.reconnect_total_s <= 0.0) {
      return cause;
    }
    const Clock::time_point broke_at = Clock::now();
    const auto since_break_s = [&] {
      return std::chrono::duration<double>(Clock::now() - broke_at).count();
    };
    ReconnectBackoff backoff(PolicyOf(options), std::random_device{}());
    while (backoff.attempts() < max_attempts) {
      const std::optional<double> delay_s = backoff.NextDelayS(since_break_s());
      if (!delay_s) break;
      std::this_thread::sleep_for(Seconds(*delay_s));
      Status started = StartStream(/*resume=*/true);
      if (started.ok()) {
        std::lock_guard lock(mutex);
        ++progress.reconnects;
        return started;
      }
      if (!IsRetryable(started.code())) return started;
      cause = started;
    }
    return {cause.code(), "ingest: gave up after " + std::to_string(backoff.attempts()) +
                              " reconnect attempts in " + FormatSeconds(since_break_s()) +
                              " s (reconnect_total_s " + FormatSeconds(options.reconnect_total_s) +
                              "); last error: " + cause.message()};
  }

  Status RejectionErrorLocked() const {
    if (!options.stop_on_rejection || rejections.empty()) return Status::Ok();
    const FrameRejection& first = rejections.front();
    return FailedPreconditionError("frame seq " + std::to_string(first.seq) +
                                   " rejected by the server: " + first.reason);
  }

  // Waits until `ready` holds, the stream ended, or no ack came for ack_timeout_s. Returns
  // OK when ready; recovers (reconnect + resend) otherwise and tells the caller to wait again
  // through `retry`. The time spent reconnecting (bounded by reconnect_total_s) moves
  // `*deadline` on: it bounds the wait for acks of a live server, not an outage.
  Status WaitFor(const std::function<bool()>& ready, Clock::time_point* deadline, bool* retry) {
    *retry = false;
    std::unique_lock lock(mutex);
    while (true) {
      MAPSERVER_RETURN_IF_ERROR(RejectionErrorLocked());
      if (ready()) return Status::Ok();
      const Clock::time_point stall_at = last_ack_time + Seconds(options.ack_timeout_s);
      if (stream_ended || Clock::now() >= stall_at) break;
      if (Clock::now() >= *deadline) {
        return {StatusCode::kDeadlineExceeded,
                "ingest: " + std::to_string(unacked.size()) + " frames unacknowledged (first seq " +
                    std::to_string(unacked.empty() ? 0 : unacked.front().seq) + ")"};
      }
      changed.wait_until(lock, std::min(stall_at, *deadline));
    }
    lock.unlock();
    *retry = true;
    const Clock::time_point recovering_since = Clock::now();
    Status recovered = Recover();
    if (*deadline != Clock::time_point::max()) *deadline += Clock::now() - recovering_since;
    return recovered;
  }
};

IngestSession::IngestSession(std::unique_ptr<State> state) : state_(std::move(state)) {}

IngestSession::~IngestSession() {
  if (state_->stream == nullptr || state_->stream_finished) return;
  state_->context->TryCancel();
  if (state_->reader.joinable()) state_->reader.join();
  (void)state_->stream->Finish();
}

StatusOr<std::unique_ptr<IngestSession>> IngestSession::Open(const MapClient& client,
                                                             const IngestOptions& options) {
  if (options.robot_id.empty()) return InvalidArgumentError("robot_id: must not be empty");
  if (options.map_id.empty()) return InvalidArgumentError("map_id: must not be empty");
  if (options.max_in_flight < 1) return InvalidArgumentError("max_in_flight: must be >= 1");
  if (!std::isfinite(options.ack_timeout_s) || options.ack_timeout_s <= 0.0 ||
      options.ack_timeout_s > 1e6) {
    return InvalidArgumentError("ack_timeout_s: expected a number in (0, 1e6]");
  }
  MAPSERVER_RETURN_IF_ERROR(ValidateReconnectPolicy(PolicyOf(options)));
  // An empty scan checks the encoding's own settings (layout, compression, level, step).
  if (StatusOr<EncodedPoints> none = EncodePoints({}, options.point_encoding); !none.ok()) return none.status();
  if (options.max_reconnects && *options.max_reconnects < 0) {
    return InvalidArgumentError("max_reconnects: expected a number >= 0 (or unset), got " +
                                std::to_string(*options.max_reconnects));
  }
  auto state = std::make_unique<State>();
  state->client = client.impl_.get();
  state->options = options;
  MAPSERVER_RETURN_IF_ERROR(state->StartStream(options.resume));
  {
    std::lock_guard lock(state->mutex);
    state->last_durable_at_open = state->accepted_last_durable;
    state->last_seq_sent = state->accepted_last_durable;
  }
  return std::unique_ptr<IngestSession>(new IngestSession(std::move(state)));
}

uint64_t IngestSession::last_durable_seq_at_open() const { return state_->last_durable_at_open; }

uint32_t IngestSession::max_points_per_frame() const {
  std::lock_guard lock(state_->mutex);
  return state_->max_points_per_frame;
}

uint64_t IngestSession::max_message_bytes() const {
  std::lock_guard lock(state_->mutex);
  return state_->max_message_bytes;
}

double IngestSession::max_frames_per_s() const {
  std::lock_guard lock(state_->mutex);
  return state_->max_frames_per_s;
}

std::optional<Geodetic> IngestSession::map_origin() const {
  std::lock_guard lock(state_->mutex);
  return state_->map_origin;
}

Status IngestSession::Send(IngestFrame frame) {
  State& s = *state_;
  if (s.finished) return FailedPreconditionError("ingest: Send after Finish");
  if (!s.failed.ok()) return s.failed;
  if (frame.seq == 0) return InvalidArgumentError("seq: must be >= 1");
  if (frame.seq <= s.last_durable_at_open) {
    std::lock_guard lock(s.mutex);
    ++s.progress.frames_skipped;
    return Status::Ok();
  }
  if (frame.seq <= s.last_seq_sent) {
    return InvalidArgumentError("seq: " + std::to_string(frame.seq) +
                                " is not above the previous frame's " +
                                std::to_string(s.last_seq_sent));
  }
  if (s.options.estimate && frame.probabilities.empty()) MAPSERVER_RETURN_IF_ERROR(s.options.estimate(frame));
  const uint32_t max_points = max_points_per_frame();
  if (max_points > 0 && frame.scan.points_sensor.size() > max_points) {
    return InvalidArgumentError("frame seq " + std::to_string(frame.seq) + ": " +
                                std::to_string(frame.scan.points_sensor.size()) +
                                " points, the server accepts at most " +
                                std::to_string(max_points));
  }
  StatusOr<std::shared_ptr<const v1::IngestRequest>> request = EncodeFrame(frame, s.options.point_encoding);
  if (!request.ok()) return request.status();
  PendingFrame pending{frame.seq, static_cast<uint32_t>(frame.scan.points_sensor.size()), std::move(*request)};
  // The server would end the whole stream, and the session with it, with RESOURCE_EXHAUSTED:
  // refuse this one frame instead, naming the sizes.
  const uint64_t max_bytes = max_message_bytes();
  if (max_bytes > 0 && pending.request->ByteSizeLong() > max_bytes) {
    return InvalidArgumentError("frame seq " + std::to_string(frame.seq) + ": " +
                                std::to_string(pending.request->ByteSizeLong()) +
                                " bytes encoded, the server reads at most " +
                                std::to_string(max_bytes) + " (max_message_bytes)");
  }
  Clock::time_point no_deadline = Clock::time_point::max();
  bool retry = true;
  while (retry) {
    MAPSERVER_RETURN_IF_ERROR(s.WaitFor(
        [&] { return s.unacked.size() < s.options.max_in_flight; }, &no_deadline, &retry));
  }
  {
    std::lock_guard lock(s.mutex);
    s.unacked.push_back(pending);
    ++s.progress.frames_sent;
    s.progress.max_in_flight_seen =
        std::max(s.progress.max_in_flight_seen, static_cast<uint32_t>(s.unacked.size()));
    if (s.unacked.size() == 1) s.last_ack_time = Clock::now();
  }
  s.last_seq_sent = frame.seq;
  // A failed write means the stream broke; the frame is kept and resent by Recover.
  if (!s.stream->Write(*pending.request)) MAPSERVER_RETURN_IF_ERROR(s.Recover());
  return Status::Ok();
}

Status IngestSession::Finish(double timeout_s) {
  State& s = *state_;
  if (s.finished) return FailedPreconditionError("ingest: Finish called twice");
  if (!s.failed.ok()) return s.failed;
  Clock::time_point deadline = Clock::now() + Seconds(std::clamp(timeout_s, 0.0, 1e6));
  bool retry = true;
  while (retry) {
    MAPSERVER_RETURN_IF_ERROR(s.WaitFor([&] { return s.unacked.empty(); }, &deadline, &retry));
  }
  s.finished = true;
  s.stream->WritesDone();
  {
    // The server ends the stream after our half-close; do not wait for ever if it does not.
    std::unique_lock lock(s.mutex);
    if (!s.changed.wait_until(lock, std::min(deadline, Clock::now() + Seconds(5.0)),
                              [&] { return s.stream_ended; })) {
      s.context->TryCancel();
    }
  }
  if (s.reader.joinable()) s.reader.join();
  const grpc::Status status = s.stream->Finish();
  s.stream_finished = true;
  std::lock_guard lock(s.mutex);
  MAPSERVER_RETURN_IF_ERROR(s.RejectionErrorLocked());
  // Every frame is acknowledged; how the server ended the stream after that changes nothing
  // for the frames, but a real error is still worth reporting.
  if (!status.ok() && status.error_code() != grpc::StatusCode::CANCELLED) {
    return FromGrpcStatus(status);
  }
  return Status::Ok();
}

IngestProgress IngestSession::progress() const {
  std::lock_guard lock(state_->mutex);
  return state_->progress;
}

std::vector<FrameRejection> IngestSession::rejections() const {
  std::lock_guard lock(state_->mutex);
  return state_->rejections;
}

std::optional<Pose> IngestSession::latest_pose() const {
  std::lock_guard lock(state_->mutex);
  return state_->latest_pose;
}

}  // namespace mapserver::client
