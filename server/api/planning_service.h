// gRPC service mapserver.v1.PlanningService (routes on the map's road network).
// The first draft answers every method with UNIMPLEMENTED; later issues fill them in here,
// converting between proto and core types at this edge.
// Thread-safety: the service object is shared by all calls and has no mutable state.
#pragma once

#include "mapserver/v1/planning.grpc.pb.h"

namespace mapserver::api {

namespace v1 = ::mapserver::v1;

class PlanningServiceImpl final : public v1::PlanningService::CallbackService {
 public:
  grpc::ServerUnaryReactor* PlanRoute(grpc::CallbackServerContext* context,
                                      const v1::PlanRouteRequest* request,
                                      v1::PlanRouteResponse* response) override;
};

}  // namespace mapserver::api
