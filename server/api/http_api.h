// The HTTP mirror of the map queries (DESIGN §2 "HTTP"), on the server's HTTP port:
//
//   GET /api/v1/maps                          the maps, as JSON
//   GET /api/v1/maps/{map_id}                 one map
//   GET /api/v1/maps/{map_id}/region          GetRegion: JSON cells, or the packed 32-byte cells
//                                             (common/packed_cells.h) with format=binary or
//                                             Accept: application/octet-stream
//   GET /api/v1/maps/{map_id}/costmap         GetCostmap as JSON
//   GET /api/v1/maps/{map_id}/changes         StreamChanges as server-sent events
//   POST /api/v1/maps                         CreateMap from a JSON body (admin)
//   POST /api/v1/maps/{map_id}/robots/{robot_id}/token   RotateRobotToken (admin): {token}
//   DELETE /api/v1/maps/{map_id}/robots/{robot_id}       RevokeRobot (admin): 204
//   GET /api/v1/maps/{map_id}/route           PlanRoute
//   GET /api/v1/maps/{map_id}/roads.geojson   the road network (© OpenStreetMap contributors)
//   GET /api/v1/maps/{map_id}/robots          the map's robots with their latest poses
//   GET /api/v1/maps/{map_id}/poses           StreamPoses of the map's robots as server-sent events
//   GET /api/v1/robots/{robot_id}/pose        GetPose as JSON
//   GET /api/v1/robots/{robot_id}/trajectory  the robot's recent poses (max_poses, default 600)
//   GET /api/v1/openapi.json                  the OpenAPI 3.0 document of all of these
//   GET /metrics                              Prometheus text exposition
//   GET /healthz, /readyz, and the web viewer's files at /   (no token)
//
// The answers are server/service/'s (AnswerGetRegion, AnswerGetCostmap, ReadBlockChange,
// AnswerPlanRoute, ChangeFeed) and IngestHub::GetPose, as gRPC's, so both transports agree cell
// by cell. Query parameters are validated before anything is read (http_params.h); unknown
// parameters are rejected. Errors as http_json.h says, the message naming the field. Tokens: `Authorization: Bearer TOKEN`, or
// `access_token=TOKEN` in the query (EventSource). Event streams hold no thread while they wait
// (http_streams.h) and are bounded in all and per token.
//
// Thread-safety: the handlers run on the HTTP front's workers; the runtime and the hub
// synchronise.
#pragma once

#include <cstddef>
#include <functional>
#include <memory>
#include <string>

#include "server/api/http_json.h"
#include "server/api/http_openapi.h"
#include "server/api/http_static.h"
#include "server/http/http_server.h"
#include "server/http/http_types.h"
#include "server/service/map_queries.h"

namespace mapserver {
class MapRuntime;
class IngestHub;
class ClusterSync;
}  // namespace mapserver

namespace mapserver::api {

class Authenticator;

struct HttpApiOptions {
  // Bounds region and costmap answers like the gRPC ones, so that both transports truncate at
  // the same cell.
  service::AnswerLimits limits;
  // Checks the bearer token of every /api/v1 and /metrics request (null: all allowed); must
  // outlive the router. 401 for a missing or unknown token, 403 for one that may not do it.
  const Authenticator* auth = nullptr;
  // Served at `/` (index.html for `/`) when non-empty and the folder exists.
  std::string web_dir;
  HealthProbes health;
  // The HTTP front's counters for /metrics (empty: none).
  std::function<http::ServerStats()> transport_stats;
  // Cluster mode's state for /metrics (null: one node on its own storage).
  const ClusterSync* cluster = nullptr;
  // Routes: the farthest a start or goal may lie from a way (routes.max_snap_distance_m).
  double max_snap_distance_m = 200.0;
  // Event streams open at once, in all and per bearer token (http.max_streams*).
  size_t max_streams = 1000;
  size_t max_streams_per_token = 64;
};

// The router of every route above. `runtime` and `hub` must outlive it; `hub` is only read
// (poses, pending frames) and may be null (poses: UNAVAILABLE, no pipeline metrics).
std::unique_ptr<http::Router> MakeApiRouter(MapRuntime* runtime, IngestHub* hub, const HttpApiOptions& options);

}  // namespace mapserver::api
