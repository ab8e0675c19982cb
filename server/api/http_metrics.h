// /metrics: the Prometheus text exposition (version 0.0.4) of the maps, the ingest pipeline,
// the robots, cluster mode's leases and logs, the HTTP front's connections and the API's requests.
// Thread-safety: RequestCounter is safe from any thread; MetricsText reads thread-safe sources.
#pragma once

#include <cstdint>
#include <functional>
#include <map>
#include <mutex>
#include <string>
#include <utility>

#include "server/http/http_server.h"

namespace mapserver {
class MapRuntime;
class IngestHub;
class ClusterSync;
}  // namespace mapserver

namespace mapserver::api {

// Requests answered by the API routes, by route and HTTP status.
class RequestCounter {
 public:
  void Count(const std::string& route, int status);
  std::map<std::pair<std::string, int>, uint64_t> Snapshot() const;

 private:
  mutable std::mutex mutex_;
  std::map<std::pair<std::string, int>, uint64_t> counts_;  // guarded by mutex_
};

struct MetricsSources {
  const MapRuntime* runtime = nullptr;
  const IngestHub* hub = nullptr;  // null: no pipeline metrics
  const RequestCounter* requests = nullptr;
  // The HTTP front's connection counters (empty: none).
  std::function<http::ServerStats()> transport;
  const ClusterSync* cluster = nullptr;  // null: not in cluster mode
};

std::string MetricsText(const MetricsSources& sources);

// A Prometheus label value with `\`, `"` and newlines escaped.
std::string LabelValue(const std::string& value);

}  // namespace mapserver::api
