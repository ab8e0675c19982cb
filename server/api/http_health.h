// HTTP liveness and readiness routes for load balancers and orchestrators:
//   GET /healthz  200 "ok" whenever the process answers HTTP at all (liveness);
//   GET /readyz   200 "ready" while `ready()` is true, 503 "not ready" otherwise (readiness).
// Thread-safety: `ready` is called from HTTP worker threads and must be thread-safe.
#pragma once

#include <functional>

namespace httplib {
class Server;
}

namespace mapserver::api {

void AddHealthRoutes(httplib::Server& server, std::function<bool()> ready);

}  // namespace mapserver::api
