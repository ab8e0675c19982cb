// The routes that need no token: the web viewer's built files under `/`, /healthz and /readyz.
//   GET /healthz  200 "ok" whenever the process answers HTTP at all (liveness);
//   GET /readyz   200 "ready" while `ready()` is true, else 503 with what is not ready (the
//                 `detail()` lines, e.g. acknowledged frames lost at start-up).
// Thread-safety: `ready` and `detail` are called from I/O threads and must be thread-safe and
// quick (the probes run inline, never behind a busy worker).
#pragma once

#include <functional>
#include <string>

#include "server/http/http_types.h"

namespace mapserver::api {

struct HealthProbes {
  std::function<bool()> ready;
  // Text appended to /readyz (both answers) when not empty: what an operator must know.
  std::function<std::string()> detail;
};

void AddHealthRoutes(http::Router& router, HealthProbes probes);

// A handler serving the files under `web_dir` (GET; `/` and folders serve their index.html);
// paths that leave the folder, hidden files and anything else unknown get 404. Content types
// by extension.
http::Handler StaticFiles(std::string web_dir);

}  // namespace mapserver::api
