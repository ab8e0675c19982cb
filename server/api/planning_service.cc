#include "server/api/planning_service.h"

#include <string>

#include "server/api/unimplemented.h"

namespace mapserver::api {
namespace {

std::string Method(const char* name) {
  return std::string(v1::PlanningService::service_full_name()) + "/" + name;
}

}  // namespace

grpc::ServerUnaryReactor* PlanningServiceImpl::PlanRoute(grpc::CallbackServerContext* context,
                                                         const v1::PlanRouteRequest* /*request*/,
                                                         v1::PlanRouteResponse* /*response*/) {
  return FinishUnaryNotImplemented(context, Method("PlanRoute"));
}

}  // namespace mapserver::api
