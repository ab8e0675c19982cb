#include "server/api/admin_service.h"

#include <string>

#include "server/api/unimplemented.h"

namespace mapserver::api {
namespace {

std::string Method(const char* name) {
  return std::string(v1::AdminService::service_full_name()) + "/" + name;
}

}  // namespace

grpc::ServerUnaryReactor* AdminServiceImpl::CreateMap(grpc::CallbackServerContext* context,
                                                      const v1::CreateMapRequest* /*request*/,
                                                      v1::MapInfo* /*response*/) {
  return FinishUnaryNotImplemented(context, Method("CreateMap"));
}

grpc::ServerUnaryReactor* AdminServiceImpl::ListMaps(grpc::CallbackServerContext* context,
                                                     const v1::ListMapsRequest* /*request*/,
                                                     v1::ListMapsResponse* /*response*/) {
  return FinishUnaryNotImplemented(context, Method("ListMaps"));
}

grpc::ServerUnaryReactor* AdminServiceImpl::DeleteMap(grpc::CallbackServerContext* context,
                                                      const v1::DeleteMapRequest* /*request*/,
                                                      v1::DeleteMapResponse* /*response*/) {
  return FinishUnaryNotImplemented(context, Method("DeleteMap"));
}

grpc::ServerUnaryReactor* AdminServiceImpl::RegisterRobot(
    grpc::CallbackServerContext* context, const v1::RegisterRobotRequest* /*request*/,
    v1::RegisterRobotResponse* /*response*/) {
  return FinishUnaryNotImplemented(context, Method("RegisterRobot"));
}

grpc::ServerUnaryReactor* AdminServiceImpl::ListRobots(grpc::CallbackServerContext* context,
                                                       const v1::ListRobotsRequest* /*request*/,
                                                       v1::ListRobotsResponse* /*response*/) {
  return FinishUnaryNotImplemented(context, Method("ListRobots"));
}

}  // namespace mapserver::api
