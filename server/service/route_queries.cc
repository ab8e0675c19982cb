#include "server/service/route_queries.h"

#include <algorithm>
#include <cmath>
#include <optional>
#include <string>

namespace mapserver::service {
namespace {

StatusOr<Eigen::Vector2d> WaypointInMap(const MapHandle& map, const v1::Waypoint& waypoint, const std::string& field) {
  switch (waypoint.location_case()) {
    case v1::Waypoint::kPositionMapM: {
      const v1::Vector2& p = waypoint.position_map_m();
      if (!std::isfinite(p.x()) || !std::isfinite(p.y())) {
        return InvalidArgumentError(field + ".position_map_m: must be finite");
      }
      return Eigen::Vector2d(p.x(), p.y());
    }
    case v1::Waypoint::kGeodetic: {
      const v1::GeodeticPoint& g = waypoint.geodetic();
      if (!(std::abs(g.lat_deg()) <= 90.0)) return InvalidArgumentError(field + ".geodetic.lat_deg: expected -90..90");
      if (!(std::abs(g.lon_deg()) <= 180.0)) return InvalidArgumentError(field + ".geodetic.lon_deg: expected -180..180");
      const auto projection = map.projection();
      if (projection == nullptr) {
        return FailedPreconditionError(field + ".geodetic: map \"" + map.info().map_id +
                                       "\" has no origin yet (it takes the first GNSS fix a robot sends)");
      }
      return projection->ToMap2d(g.lat_deg(), g.lon_deg());
    }
    case v1::Waypoint::LOCATION_NOT_SET:
      break;
  }
  return InvalidArgumentError(field + ": required (position_map_m or geodetic)");
}

}  // namespace

Status AnswerPlanRoute(const MapHandle& map, const v1::PlanRouteRequest& request, double max_snap_distance_m,
                       v1::PlanRouteResponse* response) {
  planning::RouteOptions options;
  const double asked_m = request.max_snap_distance_m();
  if (!std::isfinite(asked_m) || asked_m < 0.0) {
    return InvalidArgumentError("max_snap_distance_m: must be a finite number >= 0 (0: the server's limit)");
  }
  options.max_snap_distance_m = asked_m == 0.0 ? max_snap_distance_m : std::min(asked_m, max_snap_distance_m);
  switch (request.mode()) {
    case v1::TRAVEL_MODE_VEHICLE:
      options.mode = planning::TravelMode::kVehicle;
      break;
    case v1::TRAVEL_MODE_PEDESTRIAN:
      options.mode = planning::TravelMode::kFoot;
      break;
    default:
      return InvalidArgumentError("mode: required (TRAVEL_MODE_VEHICLE or TRAVEL_MODE_PEDESTRIAN)");
  }
  if (!request.has_start()) return InvalidArgumentError("start: required");
  if (!request.has_goal()) return InvalidArgumentError("goal: required");
  auto start = WaypointInMap(map, request.start(), "start");
  if (!start.ok()) return start.status();
  auto goal = WaypointInMap(map, request.goal(), "goal");
  if (!goal.ok()) return goal.status();
  if (map.roads() == nullptr) {
    return Status(StatusCode::kFailedPrecondition,
                  "map_id: map \"" + map.info().map_id + "\" has no road network (create it with an osm_path)");
  }
  auto route = map.roads()->planner->Plan(*start, *goal, options);
  if (!route.ok()) return route.status();
  const std::optional<GeodeticOrigin> origin = map.origin();
  const auto projection = map.projection();
  for (const Eigen::Vector2d& p : route->polyline_map) {
    v1::Vector2* out = response->add_polyline_map_m();
    out->set_x(p.x());
    out->set_y(p.y());
    if (projection == nullptr || !origin) continue;  // a road network implies an origin
    const localization::GeoPoint g = projection->ToGeodetic(Eigen::Vector3d(p.x(), p.y(), 0.0));
    v1::GeodeticPoint* geo = response->add_polyline_geodetic();
    geo->set_lat_deg(g.lat_deg);
    geo->set_lon_deg(g.lon_deg);
    geo->set_alt_m(origin->alt_m);
  }
  response->set_length_m(route->length_m);
  return Status::Ok();
}

}  // namespace mapserver::service
