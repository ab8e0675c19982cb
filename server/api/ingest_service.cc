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

namespace mapserver::api {
namespace {

using Stream = grpc::ServerReaderWriter<grpc::ByteBuffer, grpc::ByteBuffer>;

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

v1::IngestResponse AckOf(const service::FrameAck& a) {
  v1::IngestResponse r;
  v1::Ack* ack = r.mutable_ack();
  ack->set_seq(a.seq);
  ack->set_durable(a.durable);
  ack->set_duplicate(a.duplicate);
  ack->set_rejection(a.rejection);
  return r;
}

// SessionAccepted.map_origin: the robot sends GNSS/INS poses converted into ENU there. A map
// without one leaves the field unset, so that the robot converts at its first GNSS fix, which
// the map then adopts.
v1::IngestResponse AcceptedOf(const service::SessionTerms& terms) {
  v1::IngestResponse accepted;
  v1::SessionAccepted* session = accepted.mutable_session_accepted();
  session->set_last_durable_seq(terms.last_durable_seq);
  session->set_max_points_per_frame(terms.limits.max_points_per_frame);
  session->set_max_message_bytes(terms.limits.max_message_bytes);
  session->set_max_frames_per_s(terms.limits.max_frames_per_s);
  if (terms.map_origin) {
    v1::GeodeticPoint* out = session->mutable_map_origin();
    out->set_lat_deg(terms.map_origin->lat_deg);
    out->set_lon_deg(terms.map_origin->lon_deg);
    out->set_alt_m(terms.map_origin->alt_m);
  }
  return accepted;
}

}  // namespace

IngestServiceImpl::IngestServiceImpl(MapRuntime* runtime, IngestHub* hub, service::IngestLimits limits,
                                     const Authenticator* auth)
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
  auto session = service::IngestSession::Open(*runtime_, *hub_, limits_, map_id, robot_id);
  if (!session.ok()) return ToGrpcStatus(session.status());

  // Shared with the session's callbacks, which an integrator may still be calling after Close.
  auto writer = std::make_shared<ResponseWriter>(stream);
  writer->Push(AcceptedOf((*session)->terms()));
  (*session)->Start({
      .ack = [writer](const service::FrameAck& ack) { writer->Push(AckOf(ack)); },
      .pose =
          [writer](const RobotPose& pose) {
            v1::IngestResponse r;
            *r.mutable_pose() = PoseToProto(pose);
            writer->Push(std::move(r));
          },
      .cancel = [context] { context->TryCancel(); },
  });

  Status protocol_error = Status::Ok();  // ends the stream, after every frame before it is answered
  const auto gone = [context] { return context->IsCancelled(); };
  while (!gone() && !(*session)->Over()) {
    (*session)->WaitForTurn(gone);  // flow control: a slow map or a robot above its frame rate
    const ReadOutcome read = ReadRequest(stream, &request);
    if (read == ReadOutcome::kEnd) break;
    if ((*session)->TokenEnded()) break;  // not taken: the robot sends it again with its new token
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
    (*session)->Submit(request.frame());
  }
  const Status ended = (*session)->Close();  // every frame answered
  writer->Close();
  return ToGrpcStatus(protocol_error.ok() ? ended : protocol_error);
}

}  // namespace mapserver::api
