#include "server/api/http_health.h"

#include <httplib.h>

#include <utility>

namespace mapserver::api {

void AddHealthRoutes(httplib::Server& server, std::function<bool()> ready) {
  server.Get("/healthz", [](const httplib::Request& /*request*/, httplib::Response& response) {
    response.set_content("ok", "text/plain");
  });
  server.Get("/readyz", [ready = std::move(ready)](const httplib::Request& /*request*/,
                                                   httplib::Response& response) {
    if (ready()) {
      response.set_content("ready", "text/plain");
    } else {
      response.status = 503;
      response.set_content("not ready", "text/plain");
    }
  });
}

}  // namespace mapserver::api
