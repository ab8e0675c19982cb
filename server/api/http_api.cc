// Eigen-using headers come before <httplib.h>: it pulls in resolv.h, whose `_res` macro breaks
// Eigen.
#include "server/api/http_api.h"

#include "client/packed_cells.h"
#include "mapserver/v1/admin.pb.h"
#include "mapserver/v1/map.pb.h"
#include "server/api/admin_service.h"
#include "server/api/auth.h"
#include "server/api/map_service.h"
#include "server/api/planning_service.h"
#include "server/ingest_hub.h"
#include "server/map_runtime.h"

#include <httplib.h>
#include <nlohmann/json.hpp>
#include <spdlog/spdlog.h>

#include <atomic>
#include <charconv>
#include <chrono>
#include <cmath>
#include <condition_variable>
#include <cstdio>
#include <deque>
#include <cstdint>
#include <limits>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <set>
#include <sstream>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

namespace mapserver::api {
namespace {

using nlohmann::json;

constexpr const char* kJson = "application/json";
constexpr const char* kOctetStream = "application/octet-stream";
// The id part of a path: the ids are [A-Za-z0-9_.-] (ValidateEntityId), anything else is
// answered by the runtime's validation.
constexpr const char* kIdPattern = "([^/]+)";

// The query parameter that carries a bearer token where headers cannot (EventSource).
constexpr const char* kAccessTokenParam = "access_token";

// --- Errors ---

void SetError(const Status& status, httplib::Response& response) {
  response.status = HttpStatusOf(status.code());
  if (status.code() == StatusCode::kUnauthenticated) response.set_header("WWW-Authenticate", "Bearer");
  const json body = {{"error", {{"code", StatusCodeName(status.code())}, {"message", status.message()}}}};
  response.set_content(body.dump(), kJson);
}

void SetJson(const json& body, httplib::Response& response) {
  response.status = 200;
  response.set_content(body.dump(), kJson);
}

// --- Query parameters ---

// INVALID_ARGUMENT naming the first parameter of `request` that is not in `known`, or one
// given twice.
Status CheckParams(const httplib::Request& request, const std::set<std::string_view>& known) {
  for (auto it = request.params.begin(); it != request.params.end(); ++it) {
    if (it->first == kAccessTokenParam) continue;  // checked by the auth wrapper
    if (known.count(it->first) == 0) {
      std::string names;
      for (std::string_view name : known) names += (names.empty() ? "" : ", ") + std::string(name);
      return InvalidArgumentError(it->first + ": unknown parameter (known: " +
                                  (names.empty() ? std::string("none") : names) + ")");
    }
    if (request.params.count(it->first) > 1) {
      return InvalidArgumentError(it->first + ": given more than once");
    }
  }
  return Status::Ok();
}

std::optional<std::string> Param(const httplib::Request& request, const std::string& name) {
  if (!request.has_param(name.c_str())) return std::nullopt;
  return request.get_param_value(name.c_str());
}

std::vector<std::string> SplitCommas(const std::string& text) {
  std::vector<std::string> parts;
  size_t start = 0;
  while (true) {
    const size_t comma = text.find(',', start);
    parts.push_back(text.substr(start, comma == std::string::npos ? std::string::npos : comma - start));
    if (comma == std::string::npos) return parts;
    start = comma + 1;
  }
}

std::optional<double> ParseDouble(const std::string& text) {
  double value = 0.0;
  const char* end = text.data() + text.size();
  const auto [ptr, error] = std::from_chars(text.data(), end, value);
  if (text.empty() || error != std::errc() || ptr != end || !std::isfinite(value)) return std::nullopt;
  return value;
}

std::optional<uint64_t> ParseUnsigned(const std::string& text) {
  uint64_t value = 0;
  const char* end = text.data() + text.size();
  const auto [ptr, error] = std::from_chars(text.data(), end, value);
  if (text.empty() || error != std::errc() || ptr != end) return std::nullopt;
  return value;
}

// `count` comma-separated finite numbers; INVALID_ARGUMENT naming `field` and `layout`.
StatusOr<std::vector<double>> ParseNumbers(const std::string& field, const std::string& text,
                                           size_t count, const std::string& layout) {
  const std::vector<std::string> parts = SplitCommas(text);
  if (parts.size() != count) {
    return InvalidArgumentError(field + ": expected " + std::to_string(count) +
                                " comma-separated numbers " + layout + ", got \"" + text + "\"");
  }
  std::vector<double> values;
  for (size_t i = 0; i < parts.size(); ++i) {
    const std::optional<double> value = ParseDouble(parts[i]);
    if (!value) {
      return InvalidArgumentError(field + "[" + std::to_string(i) + "]: not a finite number: \"" +
                                  parts[i] + "\"");
    }
    values.push_back(*value);
  }
  return values;
}

StatusOr<uint64_t> ParseUnsignedParam(const std::string& field, const std::string& text,
                                      uint64_t max) {
  const std::optional<uint64_t> value = ParseUnsigned(text);
  if (!value || *value > max) {
    return InvalidArgumentError(field + ": expected an integer in [0, " + std::to_string(max) +
                                "], got \"" + text + "\"");
  }
  return *value;
}

StatusOr<v1::DynamicType> ParseType(const std::string& field, const std::string& text) {
  if (text == "static") return v1::DYNAMIC_TYPE_STATIC;
  if (text == "movable") return v1::DYNAMIC_TYPE_MOVABLE;
  if (text == "moving") return v1::DYNAMIC_TYPE_MOVING;
  return InvalidArgumentError(field + ": must be static, movable or moving, got \"" + text + "\"");
}

// --- Conversions to JSON ---

json ToJson(const v1::MapInfo& info) {
  return {
      {"map_id", info.map_id()},
      {"origin", {{"lat_deg", info.origin().lat_deg()}, {"lon_deg", info.origin().lon_deg()},
                  {"alt_m", info.origin().alt_m()}}},
      {"voxel_size_m", info.voxel_size_m()},
      {"max_range_m", info.max_range_m()},
      {"block_size_cells", info.block_size_cells()},
      {"has_road_network", info.has_road_network()},
      {"map_version", info.map_version()},
      {"created_timestamp_s", info.created_timestamp_s()},
      {"ray_tracing", info.ray_tracing()},
  };
}

json ToJson(const PackedCell& cell) {
  // Floats widen exactly to double; a reader that narrows back gets the same float.
  return {
      {"center_m", {static_cast<double>(cell.center_x_m), static_cast<double>(cell.center_y_m),
                    static_cast<double>(cell.center_z_m)}},
      {"reflectance", static_cast<double>(cell.reflectance)},
      {"p_static", static_cast<double>(cell.p_static)},
      {"p_movable", static_cast<double>(cell.p_movable)},
      {"p_moving", static_cast<double>(cell.p_moving)},
      {"last_break_scan", cell.last_break_scan},
  };
}

StatusOr<json> CellsToJson(const v1::PackedCells& packed) {
  auto cells = DecodePackedCells(packed.data(), packed.count());
  if (!cells.ok()) return cells.status();
  json out = json::array();
  for (const PackedCell& cell : *cells) out.push_back(ToJson(cell));
  return out;
}

json ToJson(const v1::Transform& t) {
  return {
      {"translation_m", {t.translation_m().x(), t.translation_m().y(), t.translation_m().z()}},
      {"rotation_wxyz", {t.rotation().w(), t.rotation().x(), t.rotation().y(), t.rotation().z()}},
  };
}

// Heading (rotation about z) of a transform message [rad].
double YawOf(const v1::Transform& t) {
  const auto& q = t.rotation();
  return std::atan2(2.0 * (q.w() * q.z() + q.x() * q.y()), 1.0 - 2.0 * (q.y() * q.y() + q.z() * q.z()));
}

json ToJson(const v1::PoseEstimate& pose) {
  json out = {
      {"robot_id", pose.robot_id()},
      {"map_id", pose.map_id()},
      {"timestamp_s", pose.timestamp_s()},
      {"seq", pose.seq()},
      {"t_map_base", ToJson(pose.t_map_base())},
      {"t_map_sensor", ToJson(pose.t_map_sensor())},
      {"covariance_x_y_yaw", json(std::vector<double>(pose.covariance_x_y_yaw().begin(),
                                                      pose.covariance_x_y_yaw().end()))},
      {"source", v1::PoseSource_Name(pose.source())},
      {"converged", pose.converged()},
      // Flat planar fields for viewers: the base's position and heading in the map frame.
      {"x", pose.t_map_base().translation_m().x()},
      {"y", pose.t_map_base().translation_m().y()},
      {"z", pose.t_map_base().translation_m().z()},
      {"yaw_rad", YawOf(pose.t_map_base())},
  };
  if (pose.has_base_geodetic()) {
    out["base_geodetic"] = {{"lat_deg", pose.base_geodetic().lat_deg()},
                            {"lon_deg", pose.base_geodetic().lon_deg()},
                            {"alt_m", pose.base_geodetic().alt_m()}};
  }
  return out;
}

std::vector<int> Bytes(const std::string& bytes) {
  std::vector<int> out;
  out.reserve(bytes.size());
  for (char c : bytes) out.push_back(static_cast<unsigned char>(c));
  return out;
}

// --- Requests to protos ---

StatusOr<v1::GetRegionRequest> RegionRequestOf(const httplib::Request& request,
                                               const std::string& map_id) {
  MAPSERVER_RETURN_IF_ERROR(CheckParams(
      request, {"box", "lod", "min_reflectance", "types", "max_cells", "format"}));
  v1::GetRegionRequest out;
  out.set_map_id(map_id);
  if (const auto box = Param(request, "box")) {
    auto values = ParseNumbers("box", *box, 6, "minx,miny,minz,maxx,maxy,maxz");
    if (!values.ok()) return values.status();
    v1::Box3* b = out.mutable_box_map();
    b->mutable_min_m()->set_x((*values)[0]);
    b->mutable_min_m()->set_y((*values)[1]);
    b->mutable_min_m()->set_z((*values)[2]);
    b->mutable_max_m()->set_x((*values)[3]);
    b->mutable_max_m()->set_y((*values)[4]);
    b->mutable_max_m()->set_z((*values)[5]);
  } else {
    return InvalidArgumentError("box: required (minx,miny,minz,maxx,maxy,maxz in the map frame [m])");
  }
  if (const auto lod = Param(request, "lod")) {
    auto value = ParseUnsignedParam("lod", *lod, kMaxLod);
    if (!value.ok()) return value.status();
    out.set_lod(static_cast<uint32_t>(*value));
  }
  if (const auto min_reflectance = Param(request, "min_reflectance")) {
    const std::optional<double> value = ParseDouble(*min_reflectance);
    if (!value || *value < 0.0 || *value > 1.0) {
      return InvalidArgumentError("min_reflectance: expected a number in [0, 1], got \"" +
                                  *min_reflectance + "\"");
    }
    out.mutable_filter()->set_min_reflectance(static_cast<float>(*value));
  }
  if (const auto types = Param(request, "types")) {
    const std::vector<std::string> names = SplitCommas(*types);
    for (size_t i = 0; i < names.size(); ++i) {
      auto type = ParseType("types[" + std::to_string(i) + "]", names[i]);
      if (!type.ok()) return type.status();
      out.mutable_filter()->add_types(*type);
    }
  }
  if (const auto max_cells = Param(request, "max_cells")) {
    auto value = ParseUnsignedParam("max_cells", *max_cells, std::numeric_limits<uint32_t>::max());
    if (!value.ok()) return value.status();
    out.set_max_cells(static_cast<uint32_t>(*value));
  }
  return out;
}

StatusOr<v1::GetCostmapRequest> CostmapRequestOf(const httplib::Request& request,
                                                 const std::string& map_id) {
  MAPSERVER_RETURN_IF_ERROR(CheckParams(request, {"box", "z", "resolution"}));
  v1::GetCostmapRequest out;
  out.set_map_id(map_id);
  const auto box = Param(request, "box");
  if (!box) return InvalidArgumentError("box: required (minx,miny,maxx,maxy in the map frame [m])");
  auto values = ParseNumbers("box", *box, 4, "minx,miny,maxx,maxy");
  if (!values.ok()) return values.status();
  out.mutable_box_map()->mutable_min_m()->set_x((*values)[0]);
  out.mutable_box_map()->mutable_min_m()->set_y((*values)[1]);
  out.mutable_box_map()->mutable_max_m()->set_x((*values)[2]);
  out.mutable_box_map()->mutable_max_m()->set_y((*values)[3]);
  const auto z = Param(request, "z");
  if (!z) return InvalidArgumentError("z: required (zmin,zmax in the map frame [m])");
  auto z_values = ParseNumbers("z", *z, 2, "zmin,zmax");
  if (!z_values.ok()) return z_values.status();
  out.set_z_min_m((*z_values)[0]);
  out.set_z_max_m((*z_values)[1]);
  if (const auto resolution = Param(request, "resolution")) {
    const std::optional<double> value = ParseDouble(*resolution);
    if (!value || *value < 0.0) {
      return InvalidArgumentError("resolution: expected a number >= 0 [m], got \"" + *resolution + "\"");
    }
    out.set_resolution_m(*value);
  }
  return out;
}

// --- Prometheus text ---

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

class MetricsWriter {
 public:
  void Family(const std::string& name, const char* type, const char* help) {
    text_ << "# HELP " << name << ' ' << help << "\n# TYPE " << name << ' ' << type << '\n';
  }
  void Sample(const std::string& name, const std::string& labels, uint64_t value) {
    text_ << name << (labels.empty() ? "" : "{" + labels + "}") << ' ' << value << '\n';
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

// Requests answered by these routes, by route and HTTP status (what /metrics reports).
class RequestCounter {
 public:
  void Count(const std::string& route, int status) {
    std::lock_guard lock(mutex_);
    ++counts_[{route, status}];
  }
  std::map<std::pair<std::string, int>, uint64_t> Snapshot() const {
    std::lock_guard lock(mutex_);
    return counts_;
  }

 private:
  mutable std::mutex mutex_;
  std::map<std::pair<std::string, int>, uint64_t> counts_;  // guarded by mutex_
};

struct ApiState {
  MapRuntime* runtime;
  IngestHub* hub;
  HttpApiOptions options;
  RequestCounter requests;
};

std::string Metrics(ApiState& state) {
  struct MapSample {
    std::string label;
    mapping::MapStats stats;
    std::optional<size_t> pending;
    std::optional<PipelineMetricsSnapshot> pipeline;
  };
  std::vector<MapSample> maps;
  for (const MapSettings& info : state.runtime->ListMaps()) {
    auto handle = state.runtime->FindMap(info.map_id);
    if (!handle.ok()) continue;  // deleted meanwhile
    MapSample sample{"map=\"" + LabelValue(info.map_id) + "\"", (*handle)->map().Stats(), std::nullopt, std::nullopt};
    if (state.hub != nullptr) {
      sample.pending = state.hub->pending(info.map_id);
      sample.pipeline = state.hub->Metrics(info.map_id);
    }
    maps.push_back(std::move(sample));
  }
  std::map<std::string, std::pair<uint64_t, uint64_t>> robots;  // map -> (registered, connected)
  if (auto listed = state.runtime->ListRobots(""); listed.ok()) {
    for (const RobotStatus& robot : *listed) {
      auto& [registered, connected] = robots[robot.registration.map_id];
      ++registered;
      if (robot.connected) ++connected;
    }
  }

  MetricsWriter out;
  out.Family("mapserver_maps", "gauge", "Number of maps the server holds.");
  out.Sample("mapserver_maps", "", maps.size());
  out.Family("mapserver_map_scans", "counter", "Scans integrated into the map since it was created.");
  for (const MapSample& m : maps) out.Sample("mapserver_map_scans", m.label, m.stats.scans);
  out.Family("mapserver_map_version", "counter", "The map's version (+1 per committed scan).");
  for (const MapSample& m : maps) out.Sample("mapserver_map_version", m.label, m.stats.version);
  out.Family("mapserver_map_blocks", "gauge", "Allocated blocks of cells of the map.");
  for (const MapSample& m : maps) out.Sample("mapserver_map_blocks", m.label, m.stats.blocks);
  out.Family("mapserver_map_known_cells", "gauge", "Observed cells of the map.");
  for (const MapSample& m : maps) out.Sample("mapserver_map_known_cells", m.label, m.stats.known_cells);
  out.Family("mapserver_map_memory_bytes", "gauge",
             "Memory the map's blocks, cells and index hold, in bytes.");
  for (const MapSample& m : maps) out.Sample("mapserver_map_memory_bytes", m.label, m.stats.memory_bytes);
  if (state.hub != nullptr) {
    out.Family("mapserver_ingest_pending_frames", "gauge",
               "Durable frames of the map waiting for its integrator.");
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
  out.Family("mapserver_http_api_requests_total", "counter",
             "Requests answered by the /api/v1 and /metrics routes, by route and status.");
  for (const auto& [key, count] : state.requests.Snapshot()) {
    out.Sample("mapserver_http_api_requests_total",
               "route=\"" + LabelValue(key.first) + "\",code=\"" + std::to_string(key.second) + "\"",
               count);
  }
  return out.str();
}

// --- Change stream ---

std::string SseEvent(const char* event, const std::string& data, std::optional<uint64_t> id) {
  std::string out = std::string("event: ") + event + "\n";
  if (id) out += "id: " + std::to_string(*id) + "\n";
  return out + "data: " + data + "\n\n";
}

StatusOr<std::string> BlockEvent(const v1::BlockChange& change) {
  auto cells = CellsToJson(change.cells());
  if (!cells.ok()) return cells.status();
  const json data = {
      {"key", {{"bx", change.key().bx()}, {"by", change.key().by()}, {"bz", change.key().bz()}}},
      {"version", change.version()},
      {"cell_size_m", change.cells().cell_size_m()},
      {"count", change.cells().count()},
      {"cells", std::move(*cells)},
  };
  return SseEvent("block", data.dump(), change.version());
}

// A block event without its cells (`cells=false`): which block changed and its version, for
// clients that fetch what they show another way (the viewer's packed tiles). ~60 bytes instead of
// ~50 kB for a typical block of a KITTI scan.
std::string BlockKeyEvent(const mapping::BlockCoord& coord, uint64_t version) {
  const json data = {{"key", {{"bx", coord.x}, {"by", coord.y}, {"bz", coord.z}}}, {"version", version}};
  return SseEvent("block", data.dump(), version);
}

// Writes the catch-up, then the live changes, until the client goes, the map is deleted or the
// runtime shuts down (the same cursor logic as the gRPC StreamChanges). Returns false when the
// client went: httplib would otherwise call the provider again (and restart the stream).
bool StreamChanges(const std::shared_ptr<MapHandle>& map, uint64_t since_version, bool with_cells,
                   const MapRuntime& runtime, httplib::DataSink& sink) {
  auto write = [&sink](const std::string& text) { return sink.write(text.data(), text.size()); };
  uint64_t cursor = since_version;
  uint64_t covered = map->map().version();
  auto last_write = std::chrono::steady_clock::now();
  const auto keep_alive = std::chrono::duration<double>(kSseKeepAliveS);
  // A first comment tells the client that the stream is open before any change exists.
  if (!write(": stream open\n\n")) return false;
  while (true) {
    if (covered > cursor) {
      for (const auto& [coord, version] : map->map().BlocksChangedSince(cursor)) {
        if (!with_cells) {
          if (!write(BlockKeyEvent(coord, version))) return false;
          continue;
        }
        auto event = BlockEvent(ReadBlockChange(*map, coord));
        if (!event.ok()) {
          write(SseEvent("error", json{{"error", {{"code", StatusCodeName(event.status().code())},
                                                  {"message", event.status().message()}}}}.dump(),
                         std::nullopt));
          sink.done();
          return true;
        }
        if (!write(*event)) return false;
      }
      cursor = covered;
      last_write = std::chrono::steady_clock::now();
    }
    if (runtime.shutting_down()) break;
    if (map->deleted()) {
      write(SseEvent("error", json{{"error", {{"code", "NOT_FOUND"},
                                              {"message", "map_id: map " + map->info().map_id +
                                                              " was deleted"}}}}.dump(),
                     std::nullopt));
      break;
    }
    if (!sink.is_writable()) return false;
    if (std::chrono::steady_clock::now() - last_write > keep_alive) {
      if (!write(": keep-alive\n\n")) return false;
      last_write = std::chrono::steady_clock::now();
    }
    covered = map->WaitForVersionAbove(cursor, std::chrono::milliseconds(kChangePollMs),
                                       runtime.shutdown_flag());
  }
  sink.done();
  return true;
}

// --- OpenAPI ---

json QueryParam(const char* name, const char* description, json schema, bool required = false) {
  return {{"name", name}, {"in", "query"}, {"required", required}, {"description", description},
          {"schema", std::move(schema)}};
}

json PathParam(const char* name, const char* description) {
  return {{"name", name}, {"in", "path"}, {"required", true}, {"description", description},
          {"schema", {{"type", "string"}, {"pattern", "^[A-Za-z0-9_.-]{1,64}$"}}}};
}

json JsonResponse(const char* description, const char* schema) {
  return {{"description", description},
          {"content", {{kJson, {{"schema", {{"$ref", std::string("#/components/schemas/") + schema}}}}}}}};
}

json ErrorResponses(std::initializer_list<const char*> codes) {
  json out = json::object();
  for (const char* code : codes) out[code] = JsonResponse("Error naming the offending field", "Error");
  return out;
}

json Operation(const char* summary, json parameters, json responses) {
  return {{"summary", summary}, {"parameters", std::move(parameters)}, {"responses", std::move(responses)}};
}

json Merge(json a, const json& b) {
  a.update(b);
  return a;
}

json OpenApi() {
  const json number = {{"type", "number"}};
  const json vec3 = {{"type", "array"}, {"items", number}, {"minItems", 3}, {"maxItems", 3}};
  const json cell = {
      {"type", "object"},
      {"properties",
       {{"center_m", vec3},
        {"reflectance", number},
        {"p_static", number},
        {"p_movable", number},
        {"p_moving", number},
        {"last_break_scan", {{"type", "integer"}}}}}};
  const json transform = {
      {"type", "object"},
      {"properties",
       {{"translation_m", vec3},
        {"rotation_wxyz", {{"type", "array"}, {"items", number}, {"minItems", 4}, {"maxItems", 4}}}}}};
  const json bytes_grid = {{"type", "array"}, {"items", {{"type", "integer"}, {"minimum", 0}, {"maximum", 255}}}};
  const json schemas = {
      {"Error",
       {{"type", "object"},
        {"properties",
         {{"error",
           {{"type", "object"},
            {"properties", {{"code", {{"type", "string"}}}, {"message", {{"type", "string"}}}}}}}}}}},
      {"MapInfo",
       {{"type", "object"},
        {"properties",
         {{"map_id", {{"type", "string"}}},
          {"origin", {{"type", "object"},
                      {"properties", {{"lat_deg", number}, {"lon_deg", number}, {"alt_m", number}}}}},
          {"voxel_size_m", number},
          {"max_range_m", number},
          {"block_size_cells", {{"type", "integer"}}},
          {"has_road_network", {{"type", "boolean"}}},
          {"map_version", {{"type", "integer"}}},
          {"created_timestamp_s", number},
          {"ray_tracing", {{"type", "string"}, {"enum", mapping::RayTracingNames()}}}}}}},
      {"MapList",
       {{"type", "object"},
        {"properties", {{"maps", {{"type", "array"}, {"items", {{"$ref", "#/components/schemas/MapInfo"}}}}}}}}},
      {"Cell", cell},
      {"Region",
       {{"type", "object"},
        {"properties",
         {{"map_version", {{"type", "integer"}}},
          {"cell_size_m", number},
          {"truncated", {{"type", "boolean"}}},
          {"count", {{"type", "integer"}}},
          {"cells", {{"type", "array"}, {"items", {{"$ref", "#/components/schemas/Cell"}}}}}}}}},
      {"Costmap",
       {{"type", "object"},
        {"properties",
         {{"map_version", {{"type", "integer"}}},
          {"origin_m", {{"type", "array"}, {"items", number}, {"minItems", 2}, {"maxItems", 2}}},
          {"resolution_m", number},
          {"width", {{"type", "integer"}}},
          {"height", {{"type", "integer"}}},
          {"occupancy", bytes_grid},
          {"dominant_type", bytes_grid}}}}},
      {"Transform", transform},
      {"PoseEstimate",
       {{"type", "object"},
        {"properties",
         {{"robot_id", {{"type", "string"}}},
          {"map_id", {{"type", "string"}}},
          {"timestamp_s", number},
          {"seq", {{"type", "integer"}}},
          {"t_map_base", {{"$ref", "#/components/schemas/Transform"}}},
          {"t_map_sensor", {{"$ref", "#/components/schemas/Transform"}}},
          {"covariance_x_y_yaw", {{"type", "array"}, {"items", number}}},
          {"source", {{"type", "string"},
                      {"enum", {"POSE_SOURCE_UNSPECIFIED", "POSE_SOURCE_PROVIDED",
                                "POSE_SOURCE_LOCALIZED", "POSE_SOURCE_ODOMETRY"}}}},
          {"converged", {{"type", "boolean"}}}}}}},
  };
  const json map_id = PathParam("map_id", "Id of the map");
  json paths = json::object();
  paths["/api/v1/maps"]["get"] =
      Operation("List the maps, ordered by id", json::array(),
                {{"200", JsonResponse("The maps", "MapList")}});
  paths["/api/v1/maps/{map_id}"]["get"] =
      Operation("One map's settings and version", {map_id},
                Merge({{"200", JsonResponse("The map", "MapInfo")}}, ErrorResponses({"400", "404"})));
  paths["/api/v1/maps/{map_id}/region"]["get"] = Operation(
      "The cells whose centre lies in a box (GetRegion), as JSON or packed binary",
      {map_id,
       QueryParam("box", "minx,miny,minz,maxx,maxy,maxz in the map frame [m]", {{"type", "string"}}, true),
       QueryParam("lod", "Level of detail 0..8: 2^lod cells per axis merge into one",
                  {{"type", "integer"}, {"minimum", 0}, {"maximum", kMaxLod}, {"default", 0}}),
       QueryParam("min_reflectance", "Only cells with at least this reflectance, in [0, 1]",
                  {{"type", "number"}, {"minimum", 0}, {"maximum", 1}, {"default", 0}}),
       QueryParam("types", "Comma-separated most likely types to return (static, movable, moving); all when absent",
                  {{"type", "string"}}),
       QueryParam("max_cells", "At most this many cells (0: as many as fit the message limit)",
                  {{"type", "integer"}, {"minimum", 0}, {"default", 0}}),
       QueryParam("format", "json, or binary for the packed 32-byte cells (also with Accept: application/octet-stream)",
                  {{"type", "string"}, {"enum", {"json", "binary"}}, {"default", "json"}})},
      Merge({{"200",
              {{"description",
                "The cells in (z, y, x) order. Binary: count records of 32 bytes, little-endian "
                "(float32 center_x_m, center_y_m, center_z_m, reflectance, p_static, p_movable, "
                "p_moving; uint32 last_break_scan), with headers X-Map-Version, X-Cell-Size-M, "
                "X-Cell-Count, X-Truncated"},
               {"content",
                {{kJson, {{"schema", {{"$ref", "#/components/schemas/Region"}}}}},
                 {kOctetStream, {{"schema", {{"type", "string"}, {"format", "binary"}}}}}}}}}},
            ErrorResponses({"400", "404"})));
  paths["/api/v1/maps/{map_id}/costmap"]["get"] = Operation(
      "A 2D occupancy grid of a rectangle (GetCostmap), row-major (index j * width + i)",
      {map_id,
       QueryParam("box", "minx,miny,maxx,maxy in the map frame [m]", {{"type", "string"}}, true),
       QueryParam("z", "zmin,zmax: the heights of the cells that count [m]", {{"type", "string"}}, true),
       QueryParam("resolution", "Grid cell edge [m]; 0 or absent: the map's voxel size",
                  {{"type", "number"}, {"minimum", 0}, {"default", 0}})},
      Merge({{"200", JsonResponse("occupancy in percent (255: unknown); dominant_type 0 none, 1 "
                                  "static, 2 movable, 3 moving", "Costmap")}},
            ErrorResponses({"400", "404"})));
  paths["/api/v1/maps/{map_id}/changes"]["get"] = Operation(
      "Server-sent events: one `block` event (id = block version, data = {key, version, "
      "cell_size_m, count, cells}) per block changed after since_version, then live changes",
      {map_id,
       QueryParam("since_version", "Only blocks changed after this map version (default: the "
                  "Last-Event-ID header, else 0 = the whole map)",
                  {{"type", "integer"}, {"minimum", 0}}),
       QueryParam("cells", "false: block events carry only {key, version}, not the cells",
                  {{"type", "boolean"}, {"default", true}})},
      Merge({{"200", {{"description", "An endless event stream"},
                      {"content", {{"text/event-stream", {{"schema", {{"type", "string"}}}}}}}}}},
            ErrorResponses({"400", "404"})));
  paths["/api/v1/robots/{robot_id}/pose"]["get"] = Operation(
      "A robot's latest pose (GetPose), or the latest at or before timestamp_s",
      {PathParam("robot_id", "Id of the robot"),
       QueryParam("timestamp_s", "Time [s]; absent: the latest pose", {{"type", "number"}})},
      Merge({{"200", JsonResponse("The pose in the map frame", "PoseEstimate")}},
            ErrorResponses({"400", "404", "503"})));
  paths["/api/v1/maps"]["post"] = Operation(
      "Create a map (admin token): JSON body {map_id, origin: {lat_deg, lon_deg, alt_m}, "
      "voxel_size_m, max_range_m, osm_path, ray_tracing (every_ray or end_cell)}; the last four "
      "optional",
      json::array(),
      Merge({{"201", JsonResponse("The new map", "MapInfo")}},
            ErrorResponses({"400", "401", "403", "409", "413"})));
  paths["/api/v1/maps/{map_id}/route"]["get"] = Operation(
      "A route on the map's road network (PlanRoute): A* from start to goal, both snapped to the "
      "closest way of the mode",
      {map_id, QueryParam("start", "x,y in the map frame [m]", {{"type", "string"}}, true),
       QueryParam("goal", "x,y in the map frame [m]", {{"type", "string"}}, true),
       QueryParam("mode", "vehicle (respects oneway) or foot", {{"type", "string"}, {"enum", {"vehicle", "foot"}},
                                                                {"default", "vehicle"}})},
      Merge({{"200", {{"description", "{map_id, mode, length_m, polyline_map: [[x, y]], polyline_latlon: [[lat, lon]]}"},
                      {"content", {{kJson, {{"schema", {{"type", "object"}}}}}}}}}},
            ErrorResponses({"400", "404"})));
  paths["/api/v1/maps/{map_id}/roads.geojson"]["get"] = Operation(
      "The map's OSM road network as GeoJSON LineStrings (properties highway, name, layer, foot, "
      "oneway, osm_way_id); © OpenStreetMap contributors (ODbL)",
      {map_id, QueryParam("frame", "wgs84 ([lon, lat], default) or map ([x, y] in the map frame [m])",
                          {{"type", "string"}, {"enum", {"wgs84", "map"}}, {"default", "wgs84"}})},
      Merge({{"200", {{"description", "A FeatureCollection"},
                      {"content", {{"application/geo+json", {{"schema", {{"type", "object"}}}}}}}}}},
            ErrorResponses({"400", "404"})));
  paths["/api/v1/maps/{map_id}/robots"]["get"] = Operation(
      "The robots registered on the map, each with its latest pose (null when none yet)", {map_id},
      Merge({{"200", {{"description", "{robots: [{robot_id, connected, last_durable_seq, pose}]}"},
                      {"content", {{kJson, {{"schema", {{"type", "object"}}}}}}}}}},
            ErrorResponses({"400", "404"})));
  paths["/api/v1/maps/{map_id}/poses"]["get"] = Operation(
      "Server-sent events: one `pose` event (data = PoseEstimate) per integrated frame of a robot "
      "of the map, opened by each robot's latest pose",
      {map_id},
      Merge({{"200", {{"description", "An endless event stream"},
                      {"content", {{"text/event-stream", {{"schema", {{"type", "string"}}}}}}}}}},
            ErrorResponses({"400", "404", "503"})));
  paths["/api/v1/robots/{robot_id}/trajectory"]["get"] = Operation(
      "A robot's recent poses, oldest first",
      {PathParam("robot_id", "Id of the robot"),
       QueryParam("max_poses", "At most this many (default 600, at most 100000)",
                  {{"type", "integer"}, {"minimum", 0}, {"maximum", 100000}})},
      Merge({{"200", {{"description", "{robot_id, poses: [PoseEstimate]}"},
                      {"content", {{kJson, {{"schema", {{"type", "object"}}}}}}}}}},
            ErrorResponses({"400", "503"})));
  paths["/api/v1/openapi.json"]["get"] =
      Operation("This document", json::array(),
                {{"200", {{"description", "OpenAPI 3.0 document"},
                          {"content", {{kJson, {{"schema", {{"type", "object"}}}}}}}}}});
  paths["/metrics"]["get"] = Operation(
      "Prometheus text exposition: mapserver_maps, per map mapserver_map_scans, _version, "
      "_blocks, _known_cells, _memory_bytes, mapserver_ingest_pending_frames, robots, and "
      "mapserver_http_api_requests_total",
      json::array(),
      {{"200", {{"description", "Metrics"},
                {"content", {{"text/plain; version=0.0.4", {{"schema", {{"type", "string"}}}}}}}}}});
  paths["/healthz"]["get"] = Operation(
      "Liveness: 200 \"ok\" while the process answers", json::array(),
      {{"200", {{"description", "ok"}, {"content", {{"text/plain", {{"schema", {{"type", "string"}}}}}}}}}});
  paths["/readyz"]["get"] = Operation(
      "Readiness: 200 \"ready\" while serving, 503 \"not ready\" otherwise", json::array(),
      {{"200", {{"description", "ready"}}}, {"503", {{"description", "not ready"}}}});
  return {
      {"openapi", "3.0.3"},
      {"info", {{"title", "mapserver HTTP API"}, {"version", "v1"},
                {"description", "JSON mirrors of the mapserver.v1 gRPC queries"}}},
      {"paths", std::move(paths)},
      // Every /api/v1 path but this document, and /metrics, need a token (401 without).
      {"security", json::array({{{"bearer", json::array()}}})},
      {"components", {{"schemas", schemas},
                      {"securitySchemes",
                       {{"bearer", {{"type", "http"}, {"scheme", "bearer"},
                                    {"description", "Admin, read-only viewer or robot token; browsers' "
                                                    "EventSource may send it as ?access_token="}}}}}}},
  };
}

// --- Routes ---

using Handler = std::function<void(const httplib::Request&, httplib::Response&)>;

// The bearer token of an HTTP request: the Authorization header, else `access_token=`.
std::optional<std::string> BearerTokenOfRequest(const httplib::Request& request) {
  if (request.has_header("Authorization")) {
    return BearerTokenOf(std::optional<std::string>(request.get_header_value("Authorization")));
  }
  if (request.has_param(kAccessTokenParam)) return request.get_param_value(kAccessTokenParam);
  return std::nullopt;
}

// Checks the caller may do `access`, then answers with `handler`; counts the answer under
// `route`.
// `access` nullopt: no token needed (public documents).
Handler Counted(const std::shared_ptr<ApiState>& state, std::string route, Handler handler,
                std::optional<Access> access = Access::kRead) {
  return [state, route = std::move(route), handler = std::move(handler), access](
             const httplib::Request& request, httplib::Response& response) {
    if (state->options.auth != nullptr && access.has_value()) {
      if (request.get_param_value_count(kAccessTokenParam) > 1) {
        SetError(InvalidArgumentError(std::string(kAccessTokenParam) + ": given more than once"), response);
      } else if (auto who = state->options.auth->Check(BearerTokenOfRequest(request), *access); !who.ok()) {
        SetError(who.status(), response);
      } else {
        handler(request, response);
      }
    } else {
      handler(request, response);
    }
    state->requests.Count(route, response.status);
  };
}

bool WantsBinary(const httplib::Request& request, const std::optional<std::string>& format) {
  if (format) return *format == "binary";
  const std::string accept = request.get_header_value("Accept");
  return accept.find(kOctetStream) != std::string::npos;
}

void AnswerRegion(ApiState& state, const httplib::Request& request, httplib::Response& response) {
  const std::string map_id = request.matches[1];
  auto proto = RegionRequestOf(request, map_id);
  if (!proto.ok()) return SetError(proto.status(), response);
  const std::optional<std::string> format = Param(request, "format");
  if (format && *format != "json" && *format != "binary") {
    return SetError(InvalidArgumentError("format: must be json or binary, got \"" + *format + "\""),
                    response);
  }
  auto map = state.runtime->FindMap(map_id);
  if (!map.ok()) return SetError(map.status(), response);
  v1::GetRegionResponse answer;
  const Status status = AnswerGetRegion(**map, *proto, state.options.max_message_bytes, &answer);
  if (!status.ok()) return SetError(status, response);
  if (WantsBinary(request, format)) {
    response.set_header("X-Map-Version", std::to_string(answer.map_version()));
    response.set_header("X-Cell-Size-M", json(answer.cells().cell_size_m()).dump());
    response.set_header("X-Cell-Count", std::to_string(answer.cells().count()));
    response.set_header("X-Truncated", answer.truncated() ? "true" : "false");
    response.set_content(answer.cells().data(), kOctetStream);
    return;
  }
  auto cells = CellsToJson(answer.cells());
  if (!cells.ok()) return SetError(cells.status(), response);
  SetJson({{"map_version", answer.map_version()},
           {"cell_size_m", answer.cells().cell_size_m()},
           {"truncated", answer.truncated()},
           {"count", answer.cells().count()},
           {"cells", std::move(*cells)}},
          response);
}

void AnswerCostmap(ApiState& state, const httplib::Request& request, httplib::Response& response) {
  const std::string map_id = request.matches[1];
  auto proto = CostmapRequestOf(request, map_id);
  if (!proto.ok()) return SetError(proto.status(), response);
  auto map = state.runtime->FindMap(map_id);
  if (!map.ok()) return SetError(map.status(), response);
  v1::GetCostmapResponse answer;
  const Status status = AnswerGetCostmap(**map, *proto, state.options.max_message_bytes, &answer);
  if (!status.ok()) return SetError(status, response);
  SetJson({{"map_version", answer.map_version()},
           {"origin_m", {answer.origin_map_m().x(), answer.origin_map_m().y()}},
           {"resolution_m", answer.resolution_m()},
           {"width", answer.width()},
           {"height", answer.height()},
           {"occupancy", Bytes(answer.occupancy())},
           {"dominant_type", Bytes(answer.dominant_type())}},
          response);
}

void AnswerChanges(const std::shared_ptr<ApiState>& state, const httplib::Request& request,
                   httplib::Response& response) {
  const std::string map_id = request.matches[1];
  if (Status s = CheckParams(request, {"since_version", "cells"}); !s.ok()) return SetError(s, response);
  bool with_cells = true;
  if (const auto cells = Param(request, "cells")) {
    if (*cells != "true" && *cells != "false") {
      return SetError(InvalidArgumentError("cells: expected true or false, got '" + *cells + "'"), response);
    }
    with_cells = *cells == "true";
  }
  uint64_t since_version = 0;
  if (const auto since = Param(request, "since_version")) {
    auto value = ParseUnsignedParam("since_version", *since, std::numeric_limits<uint64_t>::max());
    if (!value.ok()) return SetError(value.status(), response);
    since_version = *value;
  } else if (request.has_header("Last-Event-ID")) {
    auto value = ParseUnsignedParam("Last-Event-ID", request.get_header_value("Last-Event-ID"),
                                    std::numeric_limits<uint64_t>::max());
    if (!value.ok()) return SetError(value.status(), response);
    since_version = *value;
  }
  auto map = state->runtime->FindMap(map_id);
  if (!map.ok()) return SetError(map.status(), response);
  if (state->runtime->shutting_down()) {
    return SetError(UnavailableError("the server is shutting down"), response);
  }
  response.set_header("Cache-Control", "no-cache");
  response.set_chunked_content_provider(
      "text/event-stream",
      [state, handle = *map, since_version, with_cells](size_t /*offset*/, httplib::DataSink& sink) {
        return StreamChanges(handle, since_version, with_cells, *state->runtime, sink);
      });
}

void AnswerPose(ApiState& state, const httplib::Request& request, httplib::Response& response) {
  const std::string robot_id = request.matches[1];
  if (Status s = CheckParams(request, {"timestamp_s"}); !s.ok()) return SetError(s, response);
  if (Status s = ValidateEntityId("robot_id", robot_id); !s.ok()) return SetError(s, response);
  std::optional<double> at;
  if (const auto timestamp = Param(request, "timestamp_s")) {
    at = ParseDouble(*timestamp);
    if (!at) {
      return SetError(InvalidArgumentError("timestamp_s: not a finite number: \"" + *timestamp + "\""),
                      response);
    }
  }
  if (state.hub == nullptr) return SetError(UnavailableError("poses are not available"), response);
  StatusOr<RobotPose> pose = state.hub->GetPose(robot_id, at);
  if (!pose.ok()) return SetError(pose.status(), response);
  SetJson(ToJson(PoseToProto(*pose)), response);
}

// POST /api/v1/maps: {"map_id", "origin": {"lat_deg", "lon_deg", "alt_m"}, "voxel_size_m",
// "max_range_m", "osm_path", "ray_tracing"} (the last four optional), as AdminService.CreateMap.
StatusOr<NewMap> NewMapOfBody(const std::string& body) {
  json document;
  try {
    document = json::parse(body);
  } catch (const json::exception& e) {
    return InvalidArgumentError(std::string("body: invalid JSON: ") + e.what());
  }
  if (!document.is_object()) return InvalidArgumentError("body: expected a JSON object");
  static const std::set<std::string> kKnown = {"map_id",      "origin",   "voxel_size_m",
                                               "max_range_m", "osm_path", "ray_tracing"};
  for (const auto& [key, value] : document.items()) {
    if (kKnown.count(key) == 0) return InvalidArgumentError(key + ": unknown field");
  }
  NewMap map;
  if (!document.contains("map_id") || !document["map_id"].is_string()) {
    return InvalidArgumentError("map_id: required string");
  }
  map.map_id = document["map_id"].get<std::string>();
  if (!document.contains("origin") || !document["origin"].is_object()) {
    return InvalidArgumentError("origin: required object {lat_deg, lon_deg, alt_m}");
  }
  const json& origin = document["origin"];
  for (const auto& [key, value] : origin.items()) {
    if (key != "lat_deg" && key != "lon_deg" && key != "alt_m") {
      return InvalidArgumentError("origin." + key + ": unknown field");
    }
  }
  auto number = [](const json& object, const std::string& key, const std::string& field,
                   bool required, double* out) -> Status {
    if (!object.contains(key)) {
      return required ? InvalidArgumentError(field + ": required number") : Status::Ok();
    }
    if (!object[key].is_number()) return InvalidArgumentError(field + ": expected a number");
    *out = object[key].get<double>();
    return Status::Ok();
  };
  MAPSERVER_RETURN_IF_ERROR(number(origin, "lat_deg", "origin.lat_deg", true, &map.origin.lat_deg));
  MAPSERVER_RETURN_IF_ERROR(number(origin, "lon_deg", "origin.lon_deg", true, &map.origin.lon_deg));
  MAPSERVER_RETURN_IF_ERROR(number(origin, "alt_m", "origin.alt_m", false, &map.origin.alt_m));
  MAPSERVER_RETURN_IF_ERROR(number(document, "voxel_size_m", "voxel_size_m", false, &map.voxel_size_m));
  MAPSERVER_RETURN_IF_ERROR(number(document, "max_range_m", "max_range_m", false, &map.max_range_m));
  auto optional_string = [&document](const std::string& key, std::string* out) -> Status {
    if (!document.contains(key)) return Status::Ok();
    if (!document[key].is_string()) return InvalidArgumentError(key + ": expected a string");
    *out = document[key].get<std::string>();
    return Status::Ok();
  };
  MAPSERVER_RETURN_IF_ERROR(optional_string("osm_path", &map.osm_path));
  MAPSERVER_RETURN_IF_ERROR(optional_string("ray_tracing", &map.ray_tracing));
  return map;
}

void AnswerCreateMap(ApiState& state, const httplib::Request& request, httplib::Response& response) {
  if (Status s = CheckParams(request, {}); !s.ok()) return SetError(s, response);
  auto new_map = NewMapOfBody(request.body);
  if (!new_map.ok()) return SetError(new_map.status(), response);
  auto created = state.runtime->CreateMap(*new_map);
  if (!created.ok()) return SetError(created.status(), response);
  auto handle = state.runtime->FindMap(created->map_id);
  if (!handle.ok()) return SetError(handle.status(), response);
  v1::MapInfo proto;
  ToProto(**handle, &proto);
  SetJson(ToJson(proto), response);
  response.status = 201;
}

void AnswerRobots(ApiState& state, const httplib::Request& request, httplib::Response& response) {
  const std::string map_id = request.matches[1];
  if (Status s = CheckParams(request, {}); !s.ok()) return SetError(s, response);
  auto robots = state.runtime->ListRobots(map_id);
  if (!robots.ok()) return SetError(robots.status(), response);
  json out = json::array();
  for (const RobotStatus& robot : *robots) {
    json entry = {{"robot_id", robot.registration.robot_id},
                  {"connected", robot.connected},
                  {"last_durable_seq", robot.last_durable_seq},
                  {"pose", nullptr}};
    if (state.hub != nullptr) {
      if (auto pose = state.hub->GetPose(robot.registration.robot_id, std::nullopt); pose.ok()) {
        entry["pose"] = ToJson(PoseToProto(*pose));
      }
    }
    out.push_back(std::move(entry));
  }
  SetJson({{"robots", std::move(out)}}, response);
}

void AnswerTrajectory(ApiState& state, const httplib::Request& request, httplib::Response& response) {
  const std::string robot_id = request.matches[1];
  if (Status s = CheckParams(request, {"max_poses"}); !s.ok()) return SetError(s, response);
  if (Status s = ValidateEntityId("robot_id", robot_id); !s.ok()) return SetError(s, response);
  uint64_t max_poses = 600;
  if (const auto text = Param(request, "max_poses")) {
    auto value = ParseUnsignedParam("max_poses", *text, 100000);
    if (!value.ok()) return SetError(value.status(), response);
    max_poses = *value;
  }
  if (state.hub == nullptr) return SetError(UnavailableError("poses are not available"), response);
  json poses = json::array();
  for (const RobotPose& pose : state.hub->PoseHistory(robot_id, static_cast<size_t>(max_poses))) {
    poses.push_back(ToJson(PoseToProto(pose)));
  }
  SetJson({{"robot_id", robot_id}, {"poses", std::move(poses)}}, response);
}

// GET /api/v1/maps/{map}/route?start=X,Y&goal=X,Y&mode=vehicle|foot (map frame [m]).
void AnswerRoute(ApiState& state, const httplib::Request& request, httplib::Response& response) {
  const std::string map_id = request.matches[1];
  if (Status s = CheckParams(request, {"start", "goal", "mode"}); !s.ok()) return SetError(s, response);
  v1::PlanRouteRequest proto;
  proto.set_map_id(map_id);
  for (const char* field : {"start", "goal"}) {
    const auto text = Param(request, field);
    if (!text) return SetError(InvalidArgumentError(std::string(field) + ": required (x,y in the map frame [m])"), response);
    auto xy = ParseNumbers(field, *text, 2, "x,y");
    if (!xy.ok()) return SetError(xy.status(), response);
    v1::Waypoint* waypoint = std::string(field) == "start" ? proto.mutable_start() : proto.mutable_goal();
    waypoint->mutable_position_map_m()->set_x((*xy)[0]);
    waypoint->mutable_position_map_m()->set_y((*xy)[1]);
  }
  const std::string mode = Param(request, "mode").value_or("vehicle");
  if (mode == "vehicle") {
    proto.set_mode(v1::TRAVEL_MODE_VEHICLE);
  } else if (mode == "foot" || mode == "pedestrian") {
    proto.set_mode(v1::TRAVEL_MODE_PEDESTRIAN);
  } else {
    return SetError(InvalidArgumentError("mode: must be vehicle or foot, got \"" + mode + "\""), response);
  }
  auto map = state.runtime->FindMap(map_id);
  if (!map.ok()) return SetError(map.status(), response);
  v1::PlanRouteResponse answer;
  if (Status s = AnswerPlanRoute(**map, proto, &answer); !s.ok()) return SetError(s, response);
  json polyline_map = json::array();
  json polyline_latlon = json::array();
  for (int i = 0; i < answer.polyline_map_m_size(); ++i) {
    polyline_map.push_back({answer.polyline_map_m(i).x(), answer.polyline_map_m(i).y()});
    polyline_latlon.push_back({answer.polyline_geodetic(i).lat_deg(), answer.polyline_geodetic(i).lon_deg()});
  }
  SetJson({{"map_id", map_id}, {"mode", mode == "pedestrian" ? "foot" : mode}, {"length_m", answer.length_m()},
           {"polyline_map", std::move(polyline_map)}, {"polyline_latlon", std::move(polyline_latlon)}},
          response);
}

// GET /api/v1/maps/{map}/roads.geojson[?frame=map]: the road network as a GeoJSON
// FeatureCollection of LineStrings ([lon, lat], or [x, y] map-frame metres with frame=map).
void AnswerRoads(ApiState& state, const httplib::Request& request, httplib::Response& response) {
  const std::string map_id = request.matches[1];
  if (Status s = CheckParams(request, {"frame"}); !s.ok()) return SetError(s, response);
  const std::string frame = Param(request, "frame").value_or("wgs84");
  if (frame != "wgs84" && frame != "map") {
    return SetError(InvalidArgumentError("frame: must be wgs84 or map, got \"" + frame + "\""), response);
  }
  auto map = state.runtime->FindMap(map_id);
  if (!map.ok()) return SetError(map.status(), response);
  const auto& roads = (*map)->roads();
  if (roads == nullptr) {
    return SetError(NotFoundError("map_id: map \"" + map_id + "\" has no road network"), response);
  }
  json features = json::array();
  for (const planning::RoadEdge& edge : roads->graph->edges) {
    json coordinates = json::array();
    for (const Eigen::Vector2d& p : edge.shape_map) {
      if (frame == "map") {
        coordinates.push_back({p.x(), p.y()});
      } else {
        const localization::GeoPoint g = (*map)->projection().ToGeodetic(Eigen::Vector3d(p.x(), p.y(), 0.0));
        coordinates.push_back({g.lon_deg, g.lat_deg});
      }
    }
    const bool vehicle = (edge.layers & planning::kVehicleLayer) != 0;
    features.push_back({{"type", "Feature"},
                        {"geometry", {{"type", "LineString"}, {"coordinates", std::move(coordinates)}}},
                        {"properties",
                         {{"highway", edge.highway},
                          {"name", edge.name},
                          {"layer", vehicle ? "vehicle" : "foot"},
                          {"foot", (edge.layers & planning::kFootLayer) != 0},
                          {"oneway", edge.oneway_vehicle},
                          {"osm_way_id", edge.osm_way_id}}}});
  }
  response.set_header("Cache-Control", "max-age=3600");
  response.status = 200;
  response.set_content(json{{"type", "FeatureCollection"},
                            {"frame", frame},
                            {"attribution", "© OpenStreetMap contributors"},
                            {"features", std::move(features)}}
                           .dump(),
                       "application/geo+json");
}

void AnswerPoses(const std::shared_ptr<ApiState>& state, const httplib::Request& request,
                 httplib::Response& response) {
  const std::string map_id = request.matches[1];
  if (Status s = CheckParams(request, {}); !s.ok()) return SetError(s, response);
  auto map = state->runtime->FindMap(map_id);
  if (!map.ok()) return SetError(map.status(), response);
  if (state->hub == nullptr) return SetError(UnavailableError("poses are not available"), response);
  if (state->runtime->shutting_down()) return SetError(UnavailableError("the server is shutting down"), response);
  response.set_header("Cache-Control", "no-cache");
  response.set_chunked_content_provider(
      "text/event-stream", [state, handle = *map](size_t /*offset*/, httplib::DataSink& sink) {
        auto write = [&sink](const std::string& text) { return sink.write(text.data(), text.size()); };
        const std::string& stream_map_id = handle->info().map_id;
        PoseSubscription live(*state->hub, [stream_map_id](const RobotPose& pose) { return pose.map_id == stream_map_id; });
        bool ok = write(": stream open\n\n");
        // The latest pose of each robot of the map opens the stream.
        if (auto robots = state->runtime->ListRobots(stream_map_id); ok && robots.ok()) {
          for (const RobotStatus& robot : *robots) {
            auto pose = state->hub->GetPose(robot.registration.robot_id, std::nullopt);
            if (pose.ok() && pose->map_id == stream_map_id) {
              ok = write(SseEvent("pose", ToJson(PoseToProto(*pose)).dump(), std::nullopt));
              if (!ok) break;
            }
          }
        }
        auto last_write = std::chrono::steady_clock::now();
        while (ok && !state->runtime->shutting_down() && !handle->deleted() && sink.is_writable()) {
          const std::deque<RobotPose> batch = live.Wait(std::chrono::milliseconds(kChangePollMs));
          for (const RobotPose& pose : batch) {
            ok = write(SseEvent("pose", ToJson(PoseToProto(pose)).dump(), std::nullopt));
            if (!ok) break;
            last_write = std::chrono::steady_clock::now();
          }
          if (ok && std::chrono::steady_clock::now() - last_write > std::chrono::duration<double>(kSseKeepAliveS)) {
            ok = write(": keep-alive\n\n");
            last_write = std::chrono::steady_clock::now();
          }
        }
        if (ok) sink.done();
        return ok;
      });
}

}  // namespace

int HttpStatusOf(StatusCode code) {
  switch (code) {
    case StatusCode::kOk: return 200;
    case StatusCode::kInvalidArgument: return 400;
    case StatusCode::kNotFound: return 404;
    case StatusCode::kFailedPrecondition: return 400;
    case StatusCode::kUnauthenticated: return 401;
    case StatusCode::kPermissionDenied: return 403;
    case StatusCode::kAlreadyExists: return 409;
    case StatusCode::kUnavailable: return 503;
    default: return 500;
  }
}

std::vector<std::string> ApiPaths() {
  std::vector<std::string> paths;
  const json document = OpenApi();
  for (const auto& [path, item] : document["paths"].items()) paths.push_back(path);
  return paths;
}

std::string OpenApiDocument() { return OpenApi().dump(2); }

void AddApiRoutes(httplib::Server& server, MapRuntime* runtime, IngestHub* hub,
                  const HttpApiOptions& options) {
  auto state = std::make_shared<ApiState>();
  state->runtime = runtime;
  state->hub = hub;
  state->options = options;
  const std::string id = kIdPattern;

  server.Get("/api/v1/maps", Counted(state, "/api/v1/maps", [state](const httplib::Request& request,
                                                                     httplib::Response& response) {
    if (Status s = CheckParams(request, {}); !s.ok()) return SetError(s, response);
    json maps = json::array();
    for (const MapSettings& info : state->runtime->ListMaps()) {
      auto handle = state->runtime->FindMap(info.map_id);
      if (!handle.ok()) continue;  // deleted meanwhile
      v1::MapInfo proto;
      ToProto(**handle, &proto);
      maps.push_back(ToJson(proto));
    }
    SetJson({{"maps", std::move(maps)}}, response);
  }));
  server.Get("/api/v1/maps/" + id, Counted(state, "/api/v1/maps/{map_id}",
                                           [state](const httplib::Request& request,
                                                   httplib::Response& response) {
    if (Status s = CheckParams(request, {}); !s.ok()) return SetError(s, response);
    auto handle = state->runtime->FindMap(std::string(request.matches[1]));
    if (!handle.ok()) return SetError(handle.status(), response);
    v1::MapInfo proto;
    ToProto(**handle, &proto);
    SetJson(ToJson(proto), response);
  }));
  server.Get("/api/v1/maps/" + id + "/region",
             Counted(state, "/api/v1/maps/{map_id}/region",
                     [state](const httplib::Request& request, httplib::Response& response) {
                       AnswerRegion(*state, request, response);
                     }));
  server.Get("/api/v1/maps/" + id + "/costmap",
             Counted(state, "/api/v1/maps/{map_id}/costmap",
                     [state](const httplib::Request& request, httplib::Response& response) {
                       AnswerCostmap(*state, request, response);
                     }));
  server.Get("/api/v1/maps/" + id + "/changes",
             Counted(state, "/api/v1/maps/{map_id}/changes",
                     [state](const httplib::Request& request, httplib::Response& response) {
                       AnswerChanges(state, request, response);
                     }));
  server.Post("/api/v1/maps", Counted(state, "POST /api/v1/maps",
                                      [state](const httplib::Request& request, httplib::Response& response) {
                                        AnswerCreateMap(*state, request, response);
                                      },
                                      Access::kAdmin));
  server.Get("/api/v1/maps/" + id + "/route",
             Counted(state, "/api/v1/maps/{map_id}/route",
                     [state](const httplib::Request& request, httplib::Response& response) {
                       AnswerRoute(*state, request, response);
                     }));
  server.Get("/api/v1/maps/" + id + "/roads\\.geojson",
             Counted(state, "/api/v1/maps/{map_id}/roads.geojson",
                     [state](const httplib::Request& request, httplib::Response& response) {
                       AnswerRoads(*state, request, response);
                     }));
  server.Get("/api/v1/maps/" + id + "/robots",
             Counted(state, "/api/v1/maps/{map_id}/robots",
                     [state](const httplib::Request& request, httplib::Response& response) {
                       AnswerRobots(*state, request, response);
                     }));
  server.Get("/api/v1/maps/" + id + "/poses",
             Counted(state, "/api/v1/maps/{map_id}/poses",
                     [state](const httplib::Request& request, httplib::Response& response) {
                       AnswerPoses(state, request, response);
                     }));
  server.Get("/api/v1/robots/" + id + "/trajectory",
             Counted(state, "/api/v1/robots/{robot_id}/trajectory",
                     [state](const httplib::Request& request, httplib::Response& response) {
                       AnswerTrajectory(*state, request, response);
                     }));
  server.Get("/api/v1/robots/" + id + "/pose",
             Counted(state, "/api/v1/robots/{robot_id}/pose",
                     [state](const httplib::Request& request, httplib::Response& response) {
                       AnswerPose(*state, request, response);
                     }));
  // Built once: it never changes while the server runs.
  server.Get("/api/v1/openapi.json",
             Counted(state, "/api/v1/openapi.json",
                     [document = OpenApiDocument()](const httplib::Request& /*request*/,
                                                    httplib::Response& response) {
                       response.set_content(document, kJson);
                     },
                     std::nullopt));
  server.Get("/metrics", Counted(state, "/metrics", [state](const httplib::Request& /*request*/,
                                                            httplib::Response& response) {
    response.set_content(Metrics(*state), "text/plain; version=0.0.4; charset=utf-8");
  }));
  // Registered last: httplib tries the routes in order.
  const Handler unknown = [](const httplib::Request& request, httplib::Response& response) {
    SetError(NotFoundError("path: no such endpoint: " + request.method + " " + request.path), response);
  };
  server.Get("/api/v1/(.*)", Counted(state, "unknown", unknown));
  server.Post("/api/v1/(.*)", Counted(state, "unknown", unknown));
  // Request bodies (POST) above the bound are refused with 413 before they are read.
  server.set_payload_max_length(options.max_body_bytes);
  // The web viewer's built files; a folder that does not exist only leaves the viewer out.
  if (!options.web_dir.empty() && !server.set_mount_point("/", options.web_dir)) {
    spdlog::warn("http.web_dir {}: not a folder; the web viewer is not served", options.web_dir);
  }
}

}  // namespace mapserver::api
