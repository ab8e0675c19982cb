// The HTTP mirror of the map queries (DESIGN §2 "HTTP"), on the server's HTTP port:
//
//   GET /api/v1/maps                          the maps, as JSON
//   GET /api/v1/maps/{map_id}                 one map
//   GET /api/v1/maps/{map_id}/region          GetRegion: JSON cells, or the packed 32-byte cells
//                                             (client/packed_cells.h) with format=binary or
//                                             Accept: application/octet-stream
//   GET /api/v1/maps/{map_id}/costmap         GetCostmap as JSON
//   GET /api/v1/maps/{map_id}/changes         StreamChanges as server-sent events
//   POST /api/v1/maps                         CreateMap from a JSON body (admin)
//   GET /api/v1/maps/{map_id}/robots          the map's robots with their latest poses
//   GET /api/v1/maps/{map_id}/poses           StreamPoses of the map's robots as server-sent events
//   GET /api/v1/robots/{robot_id}/pose        GetPose as JSON
//   GET /api/v1/robots/{robot_id}/trajectory  the robot's recent poses (max_poses, default 600)
//   GET /api/v1/openapi.json                  the OpenAPI 3.0 document of all of these
//   GET /metrics                              Prometheus text exposition
//
// The answers are those of the gRPC queries (api::AnswerGetRegion, AnswerGetCostmap,
// ReadBlockChange, IngestHub::GetPose), so both transports agree cell by cell. Query parameters
// are validated before anything is read; unknown parameters are rejected. Errors are
// {"error": {"code": "INVALID_ARGUMENT", "message": "..."}} with the message naming the field,
// and HTTP 400 (INVALID_ARGUMENT), 404 (NOT_FOUND, also for unknown /api/v1 paths),
// 401 (UNAUTHENTICATED, with WWW-Authenticate: Bearer), 403 (PERMISSION_DENIED),
// 409 (ALREADY_EXISTS), 413 (a body above max_message_bytes), 503 (UNAVAILABLE), 500 otherwise.
// Tokens: `Authorization: Bearer TOKEN`, or `access_token=TOKEN` in the query (EventSource).
// The static files of the web viewer (options.web_dir) are served at `/` without a token. This is the one place that maps our
// Status to HTTP codes.
//
// Thread-safety: the handlers run on httplib's worker threads; the runtime and the hub
// synchronise. A change stream holds one worker thread until the client disconnects, the map is
// deleted or the runtime shuts down (MapRuntime::BeginShutdown ends it within kChangePollMs).
#pragma once

#include <cstddef>
#include <string>
#include <vector>

#include "server/core/status.h"

namespace httplib {
class Server;
}

namespace mapserver {
class MapRuntime;
class IngestHub;
}  // namespace mapserver

namespace mapserver::api {

class Authenticator;

struct HttpApiOptions {
  // Bounds region and costmap answers like the gRPC ones (grpc.max_message_bytes), so that
  // both transports truncate at the same cell.
  size_t max_message_bytes = size_t{64} << 20;
  // Checks the bearer token of every /api/v1 and /metrics request (null: all allowed); must
  // outlive the server. 401 for a missing or unknown token, 403 for one that may not do it.
  const Authenticator* auth = nullptr;
  // Larger request bodies get 413 (http.max_body_bytes).
  size_t max_body_bytes = size_t{1} << 20;
  // Served at `/` (index.html for `/`) when non-empty and the folder exists.
  std::string web_dir;
};

// How often an idle change stream sends an SSE comment, which also detects a gone client [s].
inline constexpr double kSseKeepAliveS = 1.0;

// Registers the routes above on `server`. `runtime` and `hub` must outlive the server's
// accept loop; `hub` is only read (poses, pending frames) and may be null (pose: UNAVAILABLE,
// no pending-frame metric).
void AddApiRoutes(httplib::Server& server, MapRuntime* runtime, IngestHub* hub,
                  const HttpApiOptions& options);

// The HTTP status of an error code (see the file comment).
int HttpStatusOf(StatusCode code);

// The paths (OpenAPI templates, e.g. "/api/v1/maps/{map_id}") that AddApiRoutes serves.
std::vector<std::string> ApiPaths();

// The OpenAPI 3.0 document served at /api/v1/openapi.json.
std::string OpenApiDocument();

}  // namespace mapserver::api
