// gRPC service mapserver.v1.MapService: map queries (regions, costmaps, the change stream,
// exports).
// The first draft answers every method with UNIMPLEMENTED; later issues fill them in here,
// converting between proto and core types at this edge.
// Thread-safety: the service object is shared by all calls and has no mutable state.
#pragma once

#include "mapserver/v1/map.grpc.pb.h"

namespace mapserver::api {

namespace v1 = ::mapserver::v1;

class MapServiceImpl final : public v1::MapService::CallbackService {
 public:
  grpc::ServerUnaryReactor* GetRegion(grpc::CallbackServerContext* context,
                                      const v1::GetRegionRequest* request,
                                      v1::GetRegionResponse* response) override;
  grpc::ServerUnaryReactor* GetCostmap(grpc::CallbackServerContext* context,
                                       const v1::GetCostmapRequest* request,
                                       v1::GetCostmapResponse* response) override;
  grpc::ServerWriteReactor<v1::BlockChange>* StreamChanges(
      grpc::CallbackServerContext* context, const v1::StreamChangesRequest* request) override;
  grpc::ServerWriteReactor<v1::ExportChunk>* ExportMap(
      grpc::CallbackServerContext* context, const v1::ExportMapRequest* request) override;
};

}  // namespace mapserver::api
