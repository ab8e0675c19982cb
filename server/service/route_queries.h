// Routes on a map's road network (thesis ch. 3.4), shared by gRPC PlanningService and the HTTP
// API: A* on the OSM road graph with the straight-line heuristic; start and goal (map frame or
// latitude/longitude) are snapped to the closest point of a way the mode may use and joined to
// the route; vehicles respect oneway. Transport-free (the API's protobuf messages, no gRPC).
// Thread-safety: pure functions of the map.
#pragma once

#include "common/status.h"
#include "mapserver/v1/planning.pb.h"
#include "server/map_runtime.h"

namespace mapserver::service {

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

}  // namespace mapserver::service
