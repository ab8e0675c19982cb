#include "server/api/planning_service.h"

#include <algorithm>
#include <cmath>
#include <optional>
#include <string>

#include "server/api/grpc_status.h"
#include "server/api/raw_calls.h"

namespace mapserver::api {

grpc::ServerUnaryReactor* PlanningServiceImpl::PlanRoute(grpc::CallbackServerContext* context,
                                                         const grpc::ByteBuffer* request, grpc::ByteBuffer* response) {
  return AnswerUnaryCall<v1::PlanRouteRequest, v1::PlanRouteResponse>(
      context, request, response, [&](const v1::PlanRouteRequest& r, v1::PlanRouteResponse* out) -> Status {
        MAPSERVER_RETURN_IF_ERROR(CheckCall(auth_, *context, Access::kRead, r.map_id()));
        auto map = runtime_->FindMap(r.map_id());
        if (!map.ok()) return map.status();
        return service::AnswerPlanRoute(**map, r, max_snap_distance_m_, out);
      });
}

}  // namespace mapserver::api
