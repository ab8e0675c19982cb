#include "server/api/http_metrics.h"

#include <cstdio>
#include <optional>
#include <sstream>
#include <vector>

#include "server/cluster_sync.h"
#include "server/ingest_hub.h"
#include "server/map_runtime.h"
#include "server/pipeline_metrics.h"

namespace mapserver::api {
namespace {

class MetricsWriter {
 public:
  void Family(const std::string& name, const char* type, const char* help) {
    text_ << "# HELP " << name << ' ' << help << "\n# TYPE " << name << ' ' << type << '\n';
  }
  void Sample(const std::string& name, const std::string& labels, uint64_t value) {
    text_ << name << (labels.empty() ? "" : "{" + labels + "}") << ' ' << value << '\n';
  }
  // A family of one unlabelled sample.
  void Single(const std::string& name, const char* type, const char* help, uint64_t value) {
    Family(name, type, help);
    Sample(name, "", value);
  }
  // The _bucket (cumulative, le in seconds, +Inf last), _sum and _count lines of one histogram.
  void Histogram(const std::string& name, const std::string& labels, const LatencyHistogram::Snapshot& h) {
    uint64_t cumulative = 0;
    for (size_t i = 0; i < h.counts.size(); ++i) {
      cumulative += h.counts[i];
      char le[32];
      if (i < LatencyHistogram::kBoundsS.size()) {
        std::snprintf(le, sizeof(le), "%g", LatencyHistogram::kBoundsS[i]);
      } else {
        std::snprintf(le, sizeof(le), "+Inf");
      }
      Sample(name + "_bucket", labels + ",le=\"" + le + "\"", cumulative);
    }
    char sum[64];
    std::snprintf(sum, sizeof(sum), "%.6f", h.sum_s);
    text_ << name << "_sum{" << labels << "} " << sum << '\n';
    Sample(name + "_count", labels, h.count);
  }
  std::string str() const { return text_.str(); }

 private:
  std::ostringstream text_;
};

void ClusterMetrics(const ClusterSync& cluster, MetricsWriter& out) {
  const ClusterSyncCounters c = cluster.counters();
  out.Single("mapserver_cluster_lease_takeovers_total", "counter",
             "Maps this node became the writer of after another node held them (failovers).",
             c.lease_takeovers);
  out.Single("mapserver_cluster_leases_lost_total", "counter",
             "Maps this node stopped writing (lease lost).", c.leases_lost);
  out.Single("mapserver_cluster_frames_read_from_log_total", "counter",
             "Frames the writer queued from the shared log: appended through other nodes, or "
             "before it wrote the map.",
             c.frames_from_log);
  out.Single("mapserver_cluster_refreshes_total", "counter",
             "Reader copies of maps brought up to the store.", c.refreshes);
  out.Single("mapserver_cluster_errors_total", "counter",
             "Failed claims, refreshes and log reads (logged).", c.errors);
  const std::map<std::string, ClusterMapStatus> maps = cluster.map_status();
  out.Family("mapserver_cluster_map_writer", "gauge", "1 when this node writes the map (holds its lease), else 0.");
  for (const auto& [id, m] : maps) {
    out.Sample("mapserver_cluster_map_writer", "map=\"" + LabelValue(id) + "\",holder=\"" + LabelValue(m.holder) + "\"",
               m.writer ? 1 : 0);
  }
  out.Family("mapserver_cluster_log_lag_frames", "gauge",
             "Frames of the map's log after what this node's copy holds: the writer's pipeline backlog, or how "
             "far a reader's copy (the stored map) is behind the log.");
  for (const auto& [id, m] : maps) out.Sample("mapserver_cluster_log_lag_frames", "map=\"" + LabelValue(id) + "\"", m.lag_frames());
  out.Family("mapserver_scan_log_bytes", "gauge", "Bytes the map's scan log holds (frames not yet flushed).");
  for (const auto& [id, m] : maps) {
    if (m.log_bytes) out.Sample("mapserver_scan_log_bytes", "map=\"" + LabelValue(id) + "\"", *m.log_bytes);
  }
}

void TransportMetrics(const http::ServerStats& s, MetricsWriter& out) {
  out.Family("mapserver_http_connections", "gauge",
             "Open HTTP connections: all, those that have not yet sent a valid token, and streamed answers.");
  out.Sample("mapserver_http_connections", "state=\"open\"", s.connections_open);
  out.Sample("mapserver_http_connections", "state=\"unauthenticated\"", s.unauthenticated_open);
  out.Sample("mapserver_http_connections", "state=\"streaming\"", s.streams_open);
  out.Single("mapserver_http_connections_accepted_total", "counter", "HTTP connections accepted.",
             s.accepted_total);
  out.Family("mapserver_http_connections_refused_total", "counter",
             "HTTP connections closed at accept or evicted, by reason.");
  out.Sample("mapserver_http_connections_refused_total", "reason=\"per_address\"", s.rejected_per_address_total);
  out.Sample("mapserver_http_connections_refused_total", "reason=\"full\"", s.rejected_full_total);
  out.Sample("mapserver_http_connections_refused_total", "reason=\"evicted_unauthenticated\"",
             s.evicted_unauthenticated_total);
  out.Family("mapserver_http_timeouts_total", "counter", "HTTP connections closed by a timeout, by phase.");
  out.Sample("mapserver_http_timeouts_total", "phase=\"header\"", s.header_timeouts_total);
  out.Sample("mapserver_http_timeouts_total", "phase=\"body\"", s.body_timeouts_total);
  out.Sample("mapserver_http_timeouts_total", "phase=\"write\"", s.write_timeouts_total);
  out.Single("mapserver_http_busy_total", "counter",
             "HTTP requests answered 503 because every worker was busy.", s.busy_rejections_total);
  out.Single("mapserver_http_queued_requests", "gauge",
             "HTTP requests and stream pieces waiting for a worker.", s.queued_requests);
}

}  // namespace

void RequestCounter::Count(const std::string& route, int status) {
  std::lock_guard lock(mutex_);
  ++counts_[{route, status}];
}

std::map<std::pair<std::string, int>, uint64_t> RequestCounter::Snapshot() const {
  std::lock_guard lock(mutex_);
  return counts_;
}

std::string LabelValue(const std::string& value) {
  std::string out;
  for (char c : value) {
    if (c == '\\' || c == '"') out += '\\';
    if (c == '\n') {
      out += "\\n";
      continue;
    }
    out += c;
  }
  return out;
}

std::string MetricsText(const MetricsSources& sources) {
  struct MapSample {
    std::string label;
    mapping::MapStats stats;
    std::optional<size_t> pending;
    std::optional<PipelineMetricsSnapshot> pipeline;
  };
  std::vector<MapSample> maps;
  for (const MapSettings& info : sources.runtime->ListMaps()) {
    auto handle = sources.runtime->FindMap(info.map_id);
    if (!handle.ok()) continue;  // deleted meanwhile
    MapSample sample{"map=\"" + LabelValue(info.map_id) + "\"", (*handle)->map().Stats(), std::nullopt, std::nullopt};
    if (sources.hub != nullptr) {
      sample.pending = sources.hub->pending(info.map_id);
      sample.pipeline = sources.hub->Metrics(info.map_id);
    }
    maps.push_back(std::move(sample));
  }
  std::map<std::string, std::pair<uint64_t, uint64_t>> robots;  // map -> (registered, connected)
  if (auto listed = sources.runtime->ListRobots(""); listed.ok()) {
    for (const RobotStatus& robot : *listed) {
      auto& [registered, connected] = robots[robot.registration.map_id];
      ++registered;
      if (robot.connected) ++connected;
    }
  }

  MetricsWriter out;
  out.Single("mapserver_maps", "gauge", "Number of maps the server holds.", maps.size());
  out.Family("mapserver_map_scans", "counter", "Scans integrated into the map since it was created.");
  for (const MapSample& m : maps) out.Sample("mapserver_map_scans", m.label, m.stats.scans);
  out.Family("mapserver_map_version", "counter", "The map's version (+1 per integrated scan).");
  for (const MapSample& m : maps) out.Sample("mapserver_map_version", m.label, m.stats.version);
  out.Family("mapserver_map_blocks", "gauge", "Allocated blocks of cells of the map.");
  for (const MapSample& m : maps) out.Sample("mapserver_map_blocks", m.label, m.stats.blocks);
  out.Family("mapserver_map_known_cells", "gauge", "Observed cells of the map.");
  for (const MapSample& m : maps) out.Sample("mapserver_map_known_cells", m.label, m.stats.known_cells);
  out.Family("mapserver_map_memory_bytes", "gauge", "Memory the map's blocks, cells and index hold, in bytes.");
  for (const MapSample& m : maps) out.Sample("mapserver_map_memory_bytes", m.label, m.stats.memory_bytes);
  out.Family("mapserver_map_resident_blocks", "gauge",
             "Blocks of the map held in memory (the others are read from storage when needed).");
  for (const MapSample& m : maps) out.Sample("mapserver_map_resident_blocks", m.label, m.stats.resident_blocks);
  out.Family("mapserver_map_block_loads_total", "counter", "Blocks of the map read back from storage.");
  for (const MapSample& m : maps) out.Sample("mapserver_map_block_loads_total", m.label, m.stats.block_loads);
  out.Family("mapserver_map_block_evictions_total", "counter",
             "Stored blocks of the map dropped from memory to keep maps.memory_budget_bytes.");
  for (const MapSample& m : maps) out.Sample("mapserver_map_block_evictions_total", m.label, m.stats.block_evictions);
  if (const auto& budget = sources.runtime->memory_budget(); budget != nullptr) {
    out.Single("mapserver_block_cache_bytes", "gauge",
               "Bytes the resident blocks of all maps hold.", budget->used_bytes());
    out.Single("mapserver_block_cache_limit_bytes", "gauge",
               "maps.memory_budget_bytes as resolved at start.", budget->limit_bytes());
  }
  if (sources.hub != nullptr) {
    out.Family("mapserver_ingest_pending_frames", "gauge", "Durable frames of the map waiting for its integrator.");
    for (const MapSample& m : maps) out.Sample("mapserver_ingest_pending_frames", m.label, *m.pending);
    out.Family("mapserver_ingest_frames_integrated_total", "counter",
               "Frames put into the map by its pipeline since the server started.");
    for (const MapSample& m : maps) {
      out.Sample("mapserver_ingest_frames_integrated_total", m.label, m.pipeline ? m.pipeline->frames_integrated : 0);
    }
    out.Family("mapserver_ingest_points_integrated_total", "counter",
               "Points of the frames put into the map since the server started.");
    for (const MapSample& m : maps) {
      out.Sample("mapserver_ingest_points_integrated_total", m.label, m.pipeline ? m.pipeline->points_integrated : 0);
    }
    out.Family("mapserver_pipeline_stage_seconds", "histogram",
               "Wall time per frame of each pipeline stage: estimate (pose + per-point dynamics), integrate "
               "(map integration), durable_to_integrated (durable ack to pose published, queueing included).");
    for (const MapSample& m : maps) {
      const PipelineMetricsSnapshot empty;
      const PipelineMetricsSnapshot& p = m.pipeline ? *m.pipeline : empty;
      out.Histogram("mapserver_pipeline_stage_seconds", m.label + ",stage=\"estimate\"", p.estimate);
      out.Histogram("mapserver_pipeline_stage_seconds", m.label + ",stage=\"integrate\"", p.integrate);
      out.Histogram("mapserver_pipeline_stage_seconds", m.label + ",stage=\"durable_to_integrated\"",
                    p.durable_to_integrated);
    }
  }
  out.Family("mapserver_robots_registered", "gauge", "Robots registered for the map.");
  for (const auto& [map_id, counts] : robots) {
    out.Sample("mapserver_robots_registered", "map=\"" + LabelValue(map_id) + "\"", counts.first);
  }
  out.Family("mapserver_robots_connected", "gauge", "Registered robots with an open ingest session.");
  for (const auto& [map_id, counts] : robots) {
    out.Sample("mapserver_robots_connected", "map=\"" + LabelValue(map_id) + "\"", counts.second);
  }
  out.Single("mapserver_lost_acknowledged_frames", "gauge",
             "Frames acknowledged as durable that the start found missing from the scan log (a "
             "damaged or cut "
             "write-ahead log).",
             sources.runtime->lost_frames_total());
  if (sources.cluster != nullptr) ClusterMetrics(*sources.cluster, out);
  if (sources.transport) TransportMetrics(sources.transport(), out);
  out.Family("mapserver_http_api_requests_total", "counter",
             "Requests answered by the /api/v1 and /metrics routes, by route and HTTP status.");
  if (sources.requests != nullptr) {
    for (const auto& [key, count] : sources.requests->Snapshot()) {
      out.Sample("mapserver_http_api_requests_total",
                 "route=\"" + LabelValue(key.first) + "\",code=\"" + std::to_string(key.second) + "\"", count);
    }
  }
  return out.str();
}

}  // namespace mapserver::api
