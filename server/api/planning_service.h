// gRPC service mapserver.v1.PlanningService: routes on the map's road network (thesis ch. 3.4).
// A* on the OSM road graph with the straight-line heuristic; start and goal (map frame or
// latitude/longitude) are snapped to the closest point of a way the mode may use and joined to
// the route; vehicles respect oneway. The query function is transport-free so that the HTTP
// endpoint answers the same routes.
// Thread-safety: the service object is shared by all calls and has no mutable state.
#pragma once

#include "mapserver/v1/planning.grpc.pb.h"
#include "server/api/auth.h"
#include "server/map_runtime.h"

namespace mapserver::api {

namespace v1 = ::mapserver::v1;

// The route of `request` on `map`. INVALID_ARGUMENT naming the field (mode, start, goal, their
// coordinates); FAILED_PRECONDITION when the map has no road network; NOT_FOUND when no way of
// the mode connects start and goal.
Status AnswerPlanRoute(const MapHandle& map, const v1::PlanRouteRequest& request, v1::PlanRouteResponse* response);

class PlanningServiceImpl final : public v1::PlanningService::CallbackService {
 public:
  // `runtime` and `auth` (null: every call allowed) must outlive the service.
  explicit PlanningServiceImpl(MapRuntime* runtime, const Authenticator* auth = nullptr)
      : runtime_(runtime), auth_(auth) {}
  grpc::ServerUnaryReactor* PlanRoute(grpc::CallbackServerContext* context,
                                      const v1::PlanRouteRequest* request,
                                      v1::PlanRouteResponse* response) override;

 private:
  MapRuntime* const runtime_;
  const Authenticator* const auth_;
};

}  // namespace mapserver::api
