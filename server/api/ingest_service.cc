#include "server/api/ingest_service.h"

#include <algorithm>
#include <atomic>
#include <chrono>
#include <memory>
#include <condition_variable>
#include <deque>
#include <mutex>
#include <thread>

#include "server/api/grpc_status.h"
#include "server/api/raw_calls.h"
#include "server/pipeline/ingest_frame.h"

namespace mapserver::api {
namespace {

using Stream = grpc::ServerReaderWriter<grpc::ByteBuffer, grpc::ByteBuffer>;

// A rotated or revoked robot that sends nothing for this long is cancelled (Serve).
constexpr auto kIdleSessionEndDelay = std::chrono::seconds(2);

enum class ReadOutcome { kMessage, kEnd, kNotAMessage };

ReadOutcome ReadRequest(Stream* stream, v1::IngestRequest* request) {
  grpc::ByteBuffer bytes;
  if (!stream->Read(&bytes)) return ReadOutcome::kEnd;
  return ParseMessage(bytes, request) ? ReadOutcome::kMessage : ReadOutcome::kNotAMessage;
}

// The stream's writes, from one writer thread: acknowledgements come from the scan log's
// callback thread and poses from the integrators, neither of which may block on a slow client.
class ResponseWriter {
 public:
  explicit ResponseWriter(Stream* stream) : stream_(stream), thread_([this] { Run(); }) {}
  ~ResponseWriter() { Close(); }

  void Push(v1::IngestResponse response) {
    {
      std::lock_guard lock(mutex_);
      if (closed_) return;
      queue_.push_back(std::move(response));
    }
    wake_.notify_all();
  }
  // Writes what is queued, then stops.
  void Close() {
    {
      std::lock_guard lock(mutex_);
      if (closed_) return;
      closed_ = true;
    }
    wake_.notify_all();
    if (thread_.joinable()) thread_.join();
  }

 private:
  void Run() {
    std::unique_lock lock(mutex_);
    while (true) {
      wake_.wait(lock, [&] { return closed_ || !queue_.empty(); });
      if (queue_.empty() && closed_) return;
      v1::IngestResponse next = std::move(queue_.front());
      queue_.pop_front();
      lock.unlock();
      grpc::ByteBuffer bytes;
      if (!broken_ && (!SerializeMessage(next, &bytes).ok() || !stream_->Write(bytes))) broken_ = true;  // gone
      lock.lock();
    }
  }

  Stream* stream_;
  std::mutex mutex_;
  std::condition_variable wake_;
  std::deque<v1::IngestResponse> queue_;
  bool closed_ = false;
  bool broken_ = false;  // writer thread only
  std::thread thread_;
};

v1::IngestResponse AckOf(uint64_t seq, bool durable, bool duplicate, const std::string& rejection) {
  v1::IngestResponse r;
  v1::Ack* ack = r.mutable_ack();
  ack->set_seq(seq);
  ack->set_durable(durable);
  ack->set_duplicate(duplicate);
  ack->set_rejection(rejection);
  return r;
}

// Appends in flight; the session returns only when every callback has run.
struct Outstanding {
  std::mutex mutex;
  std::condition_variable done;
  size_t count = 0;
  void Add() {
    std::lock_guard lock(mutex);
    ++count;
  }
  void Finish() {
    {
      std::lock_guard lock(mutex);
      --count;
    }
    done.notify_all();
  }
  void WaitForZero() {
    std::unique_lock lock(mutex);
    done.wait(lock, [&] { return count == 0; });
  }
};

// SessionAccepted.map_origin: the robot sends GNSS/INS poses converted into ENU there. A map
// without one leaves the field unset, so that the robot converts at its first GNSS fix, which
// the map then adopts.
void SetMapOrigin(const GeodeticOrigin& origin, v1::SessionAccepted* session) {
  v1::GeodeticPoint* out = session->mutable_map_origin();
  out->set_lat_deg(origin.lat_deg);
  out->set_lon_deg(origin.lon_deg);
  out->set_alt_m(origin.alt_m);
}

}  // namespace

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

IngestServiceImpl::IngestServiceImpl(MapRuntime* runtime, IngestHub* hub, Limits limits, const Authenticator* auth)
    : runtime_(runtime), hub_(hub), limits_(limits), auth_(auth) {
  // Ingest is the service's only method (index 0).
  MarkMethodStreamed(0, new grpc::internal::BidiStreamingHandler<IngestServiceImpl, grpc::ByteBuffer, grpc::ByteBuffer>(
                            [](IngestServiceImpl* service, grpc::ServerContext* context, Stream* stream) {
                              return service->Serve(context, stream);
                            },
                            this));
}

grpc::Status IngestServiceImpl::Serve(grpc::ServerContext* context, Stream* stream) {
  v1::IngestRequest request;
  switch (ReadRequest(stream, &request)) {
    case ReadOutcome::kEnd:
      return grpc::Status::OK;  // the client closed at once
    case ReadOutcome::kNotAMessage:
      return ToGrpcStatus(NotAMessageError("request", request));
    case ReadOutcome::kMessage:
      break;
  }
  if (!request.has_session_start()) {
    return ToGrpcStatus(Status(StatusCode::kFailedPrecondition,
                               "session_start: the first message of a stream must be a SessionStart"));
  }
  const std::string robot_id = request.session_start().robot_id();
  const std::string map_id = request.session_start().map_id();
  if (Status allowed = CheckCall(auth_, *context, Access::kIngest, map_id, robot_id); !allowed.ok()) {
    return ToGrpcStatus(allowed);
  }
  if (Status s = ValidateEntityId("session_start.robot_id", robot_id); !s.ok()) return ToGrpcStatus(s);
  StatusOr<std::shared_ptr<MapHandle>> map = runtime_->FindMap(map_id);
  if (!map.ok()) return ToGrpcStatus(map.status());
  if (StatusOr<RobotRegistration> robot = runtime_->FindRobot(map_id, robot_id); !robot.ok()) {
    return ToGrpcStatus(NotFoundError("session_start.robot_id: robot \"" + robot_id + "\" is not registered on map \"" +
                                      map_id + "\" (AdminService.RegisterRobot)"));
  }
  // Frames this robot was told were durable and that a damaged log lost: it hears so once.
  if (std::optional<MapRuntime::LostFrames> lost = runtime_->TakeLostFrames(map_id, robot_id)) {
    return ToGrpcStatus(DataLossError(
        lost->Describe() + ": the server's log was damaged before its last start; send them again if you still "
        "hold them: the next session is accepted with last_durable_seq " + std::to_string(lost->durable_seq)));
  }
  StatusOr<std::optional<uint64_t>> last = runtime_->scan_log().LastFor(map_id, robot_id);
  if (!last.ok()) return ToGrpcStatus(last.status());
  if (Status s = hub_->PrepareMap(*map); !s.ok()) return ToGrpcStatus(s);

  // Shared with the pose listener, which an integrator may still be calling after removal.
  auto writer = std::make_shared<ResponseWriter>(stream);
  v1::IngestResponse accepted;
  v1::SessionAccepted* session = accepted.mutable_session_accepted();
  session->set_last_durable_seq(last->value_or(0));
  session->set_max_points_per_frame(limits_.max_points_per_frame);
  session->set_max_message_bytes(limits_.max_message_bytes);
  session->set_max_frames_per_s(limits_.max_frames_per_s);
  if (const std::optional<GeodeticOrigin> origin = (*map)->origin()) SetMapOrigin(*origin, session);
  writer->Push(std::move(accepted));
  runtime_->SetRobotConnected(map_id, robot_id, true);
  // A rotated token, a revocation or a new registration ends the session (the robot must come
  // back with its new token, if any): its next frame is not taken and the stream ends with
  // UNAUTHENTICATED. A robot that sends nothing within kIdleSessionEndDelay is cancelled (it
  // hears CANCELLED, then UNAUTHENTICATED when it reconnects with the old token). The ender
  // runs on the rotating caller's thread and may race the session's end: it holds the state,
  // not this frame.
  struct Ender {
    std::mutex mutex;
    grpc::ServerContext* context = nullptr;  // guarded by mutex; null once the session ended
    std::atomic<bool> ended{false};
  };
  auto ender = std::make_shared<Ender>();
  ender->context = context;
  const uint64_t ender_id = runtime_->AddSessionEnder(map_id, robot_id, [ender] {
    ender->ended = true;
    std::thread([ender] {
      std::this_thread::sleep_for(kIdleSessionEndDelay);
      std::lock_guard lock(ender->mutex);
      if (ender->context != nullptr) ender->context->TryCancel();
    }).detach();
  });
  const uint64_t listener = hub_->AddPoseListener([writer, robot_id, map_id](const RobotPose& pose) {
    if (pose.robot_id != robot_id || pose.map_id != map_id) return;
    v1::IngestResponse r;
    *r.mutable_pose() = PoseToProto(pose);
    writer->Push(std::move(r));
  });

  Outstanding outstanding;
  Status protocol_error = Status::Ok();  // ends the stream, after every frame before it is answered
  const pipeline::FrameLimits limits{limits_.max_points_per_frame};
  FrameRateLimiter rate(limits_.max_frames_per_s);
  const auto give_up = [&] { return context->IsCancelled() || runtime_->shutting_down() || ender->ended.load(); };
  while (!give_up()) {
    // Flow control: a slow map or a robot above its frame rate slows the stream.
    hub_->WaitForRoom(map_id, give_up);
    rate.WaitForToken(give_up);
    const ReadOutcome read = ReadRequest(stream, &request);
    if (read == ReadOutcome::kEnd) break;
    if (ender->ended) break;  // not taken: the robot sends it again with its new token
    if (read == ReadOutcome::kNotAMessage) {
      protocol_error = NotAMessageError("request", request);
      break;
    }
    if (!request.has_frame()) {
      protocol_error = Status(StatusCode::kFailedPrecondition,
                              request.has_session_start()
                                  ? "session_start: a stream has one SessionStart; open a new stream for another session"
                                  : "frame: expected a ScanFrame after the SessionStart");
      break;
    }
    const uint64_t seq = request.frame().seq();
    StatusOr<pipeline::IngestFrame> decoded = pipeline::DecodeScanFrame(request.frame(), limits);
    if (!decoded.ok()) {
      writer->Push(AckOf(seq, false, false, decoded.status().message()));
      continue;
    }
    // A map without an origin takes the first GNSS fix (stored before the frame is acked).
    if (decoded->gnss && !(*map)->origin()) {
      const pipeline::GnssFix& fix = *decoded->gnss;
      if (auto adopted = runtime_->AdoptOrigin(**map, {fix.lat_deg, fix.lon_deg, fix.alt_m}); !adopted.ok()) {
        writer->Push(AckOf(seq, false, false, "not stored: " + adopted.status().ToString()));
        continue;
      }
    }
    // The log keeps the wire bytes; the integrator gets the frame decoded once, here.
    std::string bytes = request.frame().SerializeAsString();
    auto frame = std::make_shared<const pipeline::IngestFrame>(std::move(*decoded));
    outstanding.Add();
    runtime_->scan_log().Append(
        map_id, storage::FrameId{robot_id, seq}, std::move(bytes),
        [writer, &outstanding, hub = hub_, handle = *map, robot_id, frame, seq](StatusOr<storage::AppendResult> r) {
          if (r.ok()) {
            if (!r->duplicate) hub->Enqueue(handle, r->position, robot_id, frame);
            writer->Push(AckOf(seq, true, r->duplicate, ""));
          } else if (r.status().code() == StatusCode::kInvalidArgument) {
            writer->Push(AckOf(seq, false, false, r.status().message()));  // names the field (seq)
          } else {
            writer->Push(AckOf(seq, false, false, "not stored: " + r.status().ToString()));
          }
          outstanding.Finish();
        });
  }
  outstanding.WaitForZero();  // every append answered (the callbacks use this frame's objects)
  hub_->RemovePoseListener(listener);
  runtime_->RemoveSessionEnder(ender_id);
  {
    std::lock_guard lock(ender->mutex);
    ender->context = nullptr;
  }
  writer->Close();
  runtime_->SetRobotConnected(map_id, robot_id, false);
  if (!protocol_error.ok()) return ToGrpcStatus(protocol_error);
  if (ender->ended) {
    return ToGrpcStatus(Status(StatusCode::kUnauthenticated,
                               "authorization: the token of robot \"" + robot_id +
                                   "\" was rotated or revoked while it streamed"));
  }
  return grpc::Status::OK;
}

}  // namespace mapserver::api
