#include "server/api/map_service.h"

#include <string>

#include "server/api/unimplemented.h"

namespace mapserver::api {
namespace {

std::string Method(const char* name) {
  return std::string(v1::MapService::service_full_name()) + "/" + name;
}

}  // namespace

grpc::ServerUnaryReactor* MapServiceImpl::GetRegion(grpc::CallbackServerContext* context,
                                                    const v1::GetRegionRequest* /*request*/,
                                                    v1::GetRegionResponse* /*response*/) {
  return FinishUnaryNotImplemented(context, Method("GetRegion"));
}

grpc::ServerUnaryReactor* MapServiceImpl::GetCostmap(grpc::CallbackServerContext* context,
                                                     const v1::GetCostmapRequest* /*request*/,
                                                     v1::GetCostmapResponse* /*response*/) {
  return FinishUnaryNotImplemented(context, Method("GetCostmap"));
}

grpc::ServerWriteReactor<v1::BlockChange>* MapServiceImpl::StreamChanges(
    grpc::CallbackServerContext* /*context*/, const v1::StreamChangesRequest* /*request*/) {
  return FinishWriteNotImplemented<v1::BlockChange>(Method("StreamChanges"));
}

grpc::ServerWriteReactor<v1::ExportChunk>* MapServiceImpl::ExportMap(
    grpc::CallbackServerContext* /*context*/, const v1::ExportMapRequest* /*request*/) {
  return FinishWriteNotImplemented<v1::ExportChunk>(Method("ExportMap"));
}

}  // namespace mapserver::api
