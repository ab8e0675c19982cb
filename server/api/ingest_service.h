// gRPC service mapserver.v1.IngestService: one bidirectional stream per robot session
// (DESIGN §2). It decodes the stream, asks server/service/ingest_session.h (which does all that
// follows but the framing) and encodes. SessionStart names the robot (registered on the map) and
// the map; every ScanFrame is validated, appended to the map's durable scan log and acknowledged
// only then (Ack.durable); new frames go to the map's integrator (IngestHub), whose poses come
// back on the stream.
// Duplicates ((robot, seq) already durable) are acknowledged with Ack.duplicate and not stored
// twice. Invalid frames get an Ack with `rejection` naming the field and the stream goes on.
// Protocol errors end the stream, after every frame before them is answered: a first message
// that is not a SessionStart, a second SessionStart or an empty message (FAILED_PRECONDITION),
// bytes that are not an IngestRequest (INVALID_ARGUMENT; the stream is registered raw and parses
// its messages itself, raw_calls.h). A rotated or revoked token ends the session (UNAUTHENTICATED
// at the next frame; an idle stream is cancelled after two seconds).
// Flow control: the session reads the next frame only when the map has room (IngestHub) and the
// robot is under limits.max_frames_per_s (a token bucket of one second's worth of frames).
// Auth: the SessionStart's robot must be the caller's (robot token) or the caller the admin;
// viewer tokens get PERMISSION_DENIED, missing or unknown ones UNAUTHENTICATED (auth.h).
// Thread-safety: one thread per stream (sync API) plus the scan log's callback thread; the
// stream's writes are serialised by a per-session mutex.
#pragma once

#include "mapserver/v1/ingest.grpc.pb.h"
#include "server/api/auth.h"
#include "server/ingest_hub.h"
#include "server/map_runtime.h"
#include "server/service/ingest_session.h"

namespace mapserver::api {

namespace v1 = ::mapserver::v1;

class IngestServiceImpl final : public v1::IngestService::Service {
 public:
  // `runtime`, `hub` and `auth` (null: every call allowed) must outlive the service.
  IngestServiceImpl(MapRuntime* runtime, IngestHub* hub, service::IngestLimits limits,
                    const Authenticator* auth = nullptr);

 private:
  // Raw: the stream's messages are parsed here, so that bytes which are not an IngestRequest
  // end the stream with INVALID_ARGUMENT (raw_calls.h).
  using RawStream = grpc::ServerReaderWriter<grpc::ByteBuffer, grpc::ByteBuffer>;
  grpc::Status Serve(grpc::ServerContext* context, RawStream* stream);

  MapRuntime* runtime_;
  IngestHub* hub_;
  const service::IngestLimits limits_;
  const Authenticator* const auth_;
};

}  // namespace mapserver::api
