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

// The server's farthest snap of a start or goal onto a way (config routes.max_snap_distance_m).
inline constexpr double kDefaultMaxSnapDistanceM = 200.0;

// The route of `request` on `map`. INVALID_ARGUMENT naming the field (mode, start, goal, their
// coordinates, max_snap_distance_m); FAILED_PRECONDITION when the map has no road network (or,
// for a geodetic waypoint, no origin); OUT_OF_RANGE naming start or goal when it lies farther
// from the mode's ways than min(request.max_snap_distance_m or the limit, `max_snap_distance_m`);
// NOT_FOUND when no way of the mode connects start and goal.
Status AnswerPlanRoute(const MapHandle& map, const v1::PlanRouteRequest& request, double max_snap_distance_m,
                       v1::PlanRouteResponse* response);

// Raw: the service parses its requests (raw_calls.h).
using PlanningServiceBase = v1::PlanningService::WithRawCallbackMethod_PlanRoute<v1::PlanningService::Service>;

class PlanningServiceImpl final : public PlanningServiceBase {
 public:
  // `runtime` and `auth` (null: every call allowed) must outlive the service.
  explicit PlanningServiceImpl(MapRuntime* runtime, const Authenticator* auth = nullptr,
                               double max_snap_distance_m = kDefaultMaxSnapDistanceM)
      : runtime_(runtime), auth_(auth), max_snap_distance_m_(max_snap_distance_m) {}
  using PlanningServiceBase::PlanRoute;
  grpc::ServerUnaryReactor* PlanRoute(grpc::CallbackServerContext* context, const grpc::ByteBuffer* request,
                                      grpc::ByteBuffer* response) override;

 private:
  MapRuntime* const runtime_;
  const Authenticator* const auth_;
  const double max_snap_distance_m_;
};

}  // namespace mapserver::api
