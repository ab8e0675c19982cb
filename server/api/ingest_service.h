// gRPC service mapserver.v1.IngestService: ingest of scans, one bidirectional stream per robot
// session (DESIGN.md §2).
// The first draft answers every method with UNIMPLEMENTED; later issues fill them in here,
// converting between proto and core types at this edge.
// Thread-safety: the service object is shared by all calls and has no mutable state.
#pragma once

#include "mapserver/v1/ingest.grpc.pb.h"

namespace mapserver::api {

namespace v1 = ::mapserver::v1;

class IngestServiceImpl final : public v1::IngestService::CallbackService {
 public:
  grpc::ServerBidiReactor<v1::IngestRequest, v1::IngestResponse>* Ingest(
      grpc::CallbackServerContext* context) override;
};

}  // namespace mapserver::api
