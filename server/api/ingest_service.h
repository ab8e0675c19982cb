// gRPC service mapserver.v1.IngestService: one bidirectional stream per robot session
// (DESIGN §2). SessionStart names the robot (registered on the map) and the map; every ScanFrame
// is validated, appended to the map's durable scan log and acknowledged only then (Ack.durable);
// new frames go to the map's integrator (IngestHub), whose poses come back on the stream.
// Duplicates ((robot, seq) already durable) are acknowledged with Ack.duplicate and not stored
// twice. Invalid frames get an Ack with `rejection` naming the field and the stream goes on.
// Flow control: the session reads the next frame only when the map has room (IngestHub).
// Thread-safety: one thread per stream (sync API) plus the scan log's callback thread; the
// stream's writes are serialised by a per-session mutex.
#pragma once

#include "mapserver/v1/ingest.grpc.pb.h"
#include "server/ingest_hub.h"
#include "server/map_runtime.h"

namespace mapserver::api {

namespace v1 = ::mapserver::v1;

class IngestServiceImpl final : public v1::IngestService::Service {
 public:
  IngestServiceImpl(MapRuntime* runtime, IngestHub* hub, uint32_t max_points_per_frame)
      : runtime_(runtime), hub_(hub), max_points_per_frame_(max_points_per_frame) {}
  grpc::Status Ingest(grpc::ServerContext* context,
                      grpc::ServerReaderWriter<v1::IngestResponse, v1::IngestRequest>* stream) override;

 private:
  MapRuntime* runtime_;
  IngestHub* hub_;
  uint32_t max_points_per_frame_;
};

}  // namespace mapserver::api
