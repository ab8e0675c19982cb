// gRPC service mapserver.v1.MapService: map queries (regions, costmaps, the change stream,
// exports) on the MapRuntime's live maps; each method decodes, asks server/service
// (map_queries.h, change_feed.h) and encodes.
//
// Thread-safety: the service object is shared by all calls; the runtime and the map synchronise.
#pragma once

#include <cstddef>

#include "mapserver/v1/map.grpc.pb.h"
#include "server/service/map_queries.h"
#include "common/status.h"
#include "server/api/auth.h"
#include "server/map_runtime.h"

namespace mapserver::api {

namespace v1 = ::mapserver::v1;

// ExportMap sends the file in chunks of this many bytes (the last may be shorter).
inline constexpr size_t kExportChunkBytes = size_t{1} << 20;
// How often a change stream looks for new versions when no commit was reported [ms].
inline constexpr int kChangePollMs = 100;

// Every method raw: the service parses its requests (raw_calls.h).
using MapServiceBase = v1::MapService::WithRawCallbackMethod_GetRegion<
    v1::MapService::WithRawCallbackMethod_GetCostmap<v1::MapService::WithRawCallbackMethod_StreamChanges<
        v1::MapService::WithRawCallbackMethod_ExportMap<v1::MapService::Service>>>>;

class MapServiceImpl final : public MapServiceBase {
 public:
  // `runtime` and `auth` (null: every call allowed) must outlive the service; answers are
  // bounded by `limits`.
  MapServiceImpl(MapRuntime* runtime, service::AnswerLimits limits, const Authenticator* auth = nullptr)
      : runtime_(runtime), limits_(limits), auth_(auth) {}

  using MapServiceBase::ExportMap;
  using MapServiceBase::GetCostmap;
  using MapServiceBase::GetRegion;
  using MapServiceBase::StreamChanges;
  grpc::ServerUnaryReactor* GetRegion(grpc::CallbackServerContext* context, const grpc::ByteBuffer* request,
                                      grpc::ByteBuffer* response) override;
  grpc::ServerUnaryReactor* GetCostmap(grpc::CallbackServerContext* context, const grpc::ByteBuffer* request,
                                       grpc::ByteBuffer* response) override;
  // Ends OK when the server shuts down, NOT_FOUND when the map is deleted, CANCELLED when the
  // client cancels.
  grpc::ServerWriteReactor<grpc::ByteBuffer>* StreamChanges(grpc::CallbackServerContext* context,
                                                            const grpc::ByteBuffer* request) override;
  grpc::ServerWriteReactor<grpc::ByteBuffer>* ExportMap(grpc::CallbackServerContext* context,
                                                        const grpc::ByteBuffer* request) override;

 private:
  Status Answer(const grpc::CallbackServerContext& context, const v1::GetRegionRequest& request,
                v1::GetRegionResponse* response) const;
  Status Answer(const grpc::CallbackServerContext& context, const v1::GetCostmapRequest& request,
                v1::GetCostmapResponse* response) const;

  MapRuntime* const runtime_;
  const service::AnswerLimits limits_;
  const Authenticator* const auth_;
};

}  // namespace mapserver::api
