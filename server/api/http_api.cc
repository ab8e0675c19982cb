// Eigen-using headers first (the road network types pull Eigen in).
#include "server/api/http_api.h"

#include <nlohmann/json.hpp>

#include <algorithm>
#include <limits>
#include <optional>
#include <set>
#include <string>
#include <utility>
#include <vector>

#include "mapserver/v1/admin.pb.h"
#include "mapserver/v1/map.pb.h"
#include "server/api/auth.h"
#include "server/api/http_metrics.h"
#include "server/api/http_params.h"
#include "server/api/http_streams.h"
#include "server/ingest_hub.h"
#include "server/map_runtime.h"
#include "server/service/change_feed.h"
#include "server/service/map_queries.h"
#include "server/service/route_queries.h"
#include "server/strict_json.h"

namespace mapserver::api {
namespace {

using nlohmann::json;

struct ApiState {
  MapRuntime* runtime = nullptr;
  IngestHub* hub = nullptr;
  HttpApiOptions options;
  RequestCounter requests;
  std::shared_ptr<StreamQuota> streams;
};

// What a handler knows of its caller.
struct Caller {
  // The bearer token as sent ("" without one); the key of the per-token stream quota.
  std::string token;
  Principal principal;  // anonymous without auth
  const Authenticator* auth = nullptr;
  // Whether the caller may read map `map_id` (a robot token: its own map only, by default).
  bool MayRead(std::string_view map_id) const { return api::MayRead(auth, principal, map_id); }
};

using ApiHandler = std::function<http::Response(const http::Request&, const Caller&)>;

std::vector<int> Bytes(const std::string& bytes) {
  std::vector<int> out;
  out.reserve(bytes.size());
  for (char c : bytes) out.push_back(static_cast<unsigned char>(c));
  return out;
}

// The bearer token of an HTTP request: the Authorization header, else `access_token=`.
std::optional<std::string> BearerTokenOfRequest(const http::Request& request) {
  if (const auto header = request.headers.Get("Authorization")) return BearerTokenOf(header);
  return request.params.Get(kAccessTokenParam);
}

// Checks the caller may do `access` (nullopt: a public document), answers with `handler` and
// counts the answer under `route`.
http::Handler Route(const std::shared_ptr<ApiState>& state, std::string route, ApiHandler handler,
                    std::optional<Access> access = Access::kRead) {
  return [state, route = std::move(route), handler = std::move(handler), access](const http::Request& request) {
    http::Response response;
    Caller caller;
    caller.token = BearerTokenOfRequest(request).value_or("");
    caller.auth = state->options.auth;
    if (state->options.auth != nullptr && access.has_value()) {
      if (request.params.Count(kAccessTokenParam) > 1) {
        response = ErrorResponse(InvalidArgumentError(std::string(kAccessTokenParam) + ": given more than once"));
      } else if (auto who = state->options.auth->Check(BearerTokenOfRequest(request), *access,
                                                       request.PathParam("map_id"));
                 !who.ok()) {
        response = ErrorResponse(who.status());
      } else {
        caller.principal = *who;
        response = handler(request, caller);
        response.authenticated = true;
      }
    } else {
      response = handler(request, caller);
    }
    state->requests.Count(route, response.status);
    return response;
  };
}

bool WantsBinary(const http::Request& request) {
  if (const auto format = request.params.Get("format")) return *format == "binary";
  const std::string accept = request.headers.Get("Accept").value_or("");
  return accept.find(kOctetStreamType) != std::string::npos;
}

http::Response AnswerMaps(const ApiState& state, const http::Request& request, const Caller& caller) {
  if (Status s = CheckParams(request.params, {}); !s.ok()) return ErrorResponse(s);
  json maps = json::array();
  for (const MapSettings& info : state.runtime->ListMaps()) {
    if (!caller.MayRead(info.map_id)) continue;  // a robot token sees its own map
    auto handle = state.runtime->FindMap(info.map_id);
    if (!handle.ok()) continue;  // deleted meanwhile
    maps.push_back(ToJson(service::MapInfoOf(**handle)));
  }
  return JsonResponse({{"maps", std::move(maps)}});
}

http::Response AnswerMap(const ApiState& state, const http::Request& request) {
  if (Status s = CheckParams(request.params, {}); !s.ok()) return ErrorResponse(s);
  auto handle = state.runtime->FindMap(request.PathParam("map_id"));
  if (!handle.ok()) return ErrorResponse(handle.status());
  return JsonResponse(ToJson(service::MapInfoOf(**handle)));
}

// A JSON region answer written as it is read: sub-pages of kJsonPageCells cells, each encoded
// and written before the next is read, so a request holds one sub-page however large its answer.
class RegionJsonBody final : public http::StreamBody {
 public:
  static constexpr size_t kJsonPageCells = 4096;
  // About what one cell's JSON takes (AppendCellJson: 150-170 bytes for map cells), reserved
  // for a sub-page at once instead of growing the text cell by cell.
  static constexpr size_t kJsonBytesPerCell = 176;

  RegionJsonBody(std::shared_ptr<MapHandle> map, service::RegionQuery query)
      : map_(std::move(map)), query_(std::move(query)), limit_(query_.page.max_cells) {}

  Next Produce(std::string* out, size_t /*max_bytes*/) override {
    if (!opened_) {
      opened_ = true;
      const double cell_size_m = map_->info().voxel_size_m * static_cast<double>(1u << query_.page.lod);
      *out += "{\"map_version\":" + std::to_string(map_->map().version()) + ",\"cell_size_m\":" +
              JsonText(json(cell_size_m)) + ",\"cells\":[";
    }
    mapping::RegionPageRequest sub = query_.page;
    sub.max_cells = std::min(kJsonPageCells, limit_ - count_);
    const mapping::RegionPage page = mapping::ReadRegionPage(map_->map(), sub);
    out->reserve(out->size() + page.cells.size() * kJsonBytesPerCell);
    for (const mapping::RegionCell& cell : page.cells) {
      if (count_++ > 0) out->push_back(',');
      AppendCellJson(service::PackedCellOf(cell), out);
    }
    query_.page.after = page.next;
    if (page.next && count_ < limit_) return Next::kMore;
    *out += "],\"count\":" + std::to_string(count_) + ",\"truncated\":" + (page.next ? "true" : "false");
    if (page.next) *out += ",\"next_page_token\":\"" + HexOf(service::RegionPageToken(query_.digest, *page.next)) + "\"";
    *out += "}";
    return Next::kEnd;
  }

 private:
  const std::shared_ptr<MapHandle> map_;
  service::RegionQuery query_;
  const size_t limit_;
  bool opened_ = false;
  size_t count_ = 0;
};

http::Response AnswerRegion(const ApiState& state, const http::Request& request) {
  const std::string& map_id = request.PathParam("map_id");
  auto proto = RegionRequestOf(request.params, map_id);
  if (!proto.ok()) return ErrorResponse(proto.status());
  auto map = state.runtime->FindMap(map_id);
  if (!map.ok()) return ErrorResponse(map.status());
  if (!WantsBinary(request)) {
    auto query = service::RegionQueryOf(**map, *proto, state.options.limits);
    if (!query.ok()) return ErrorResponse(query.status());
    http::Response response;
    response.content_type = kJsonType;
    response.stream = std::make_shared<RegionJsonBody>(*map, std::move(*query));
    return response;
  }
  v1::GetRegionResponse answer;
  if (Status s = service::AnswerGetRegion(**map, *proto, state.options.limits, &answer); !s.ok()) return ErrorResponse(s);
  {
    http::Response response;
    response.content_type = kOctetStreamType;
    response.SetHeader("X-Map-Version", std::to_string(answer.map_version()));
    response.SetHeader("X-Cell-Size-M", json(answer.cells().cell_size_m()).dump());
    response.SetHeader("X-Cell-Count", std::to_string(answer.cells().count()));
    response.SetHeader("X-Truncated", answer.truncated() ? "true" : "false");
    if (!answer.next_page_token().empty()) response.SetHeader("X-Next-Page-Token", HexOf(answer.next_page_token()));
    response.body = std::move(*answer.mutable_cells()->mutable_data());
    return response;
  }
}

http::Response AnswerCostmap(const ApiState& state, const http::Request& request) {
  const std::string& map_id = request.PathParam("map_id");
  auto proto = CostmapRequestOf(request.params, map_id);
  if (!proto.ok()) return ErrorResponse(proto.status());
  auto map = state.runtime->FindMap(map_id);
  if (!map.ok()) return ErrorResponse(map.status());
  v1::GetCostmapResponse answer;
  if (Status s = service::AnswerGetCostmap(**map, *proto, state.options.limits, &answer); !s.ok()) {
    return ErrorResponse(s);
  }
  json body = {{"map_version", answer.map_version()},
               {"origin_m", {answer.origin_map_m().x(), answer.origin_map_m().y()}},
               {"resolution_m", answer.resolution_m()},
               {"width", answer.width()},
               {"height", answer.height()},
               {"occupancy", Bytes(answer.occupancy())},
               {"dominant_type", Bytes(answer.dominant_type())}};
  body["truncated"] = answer.truncated();
  body["first_row"] = answer.first_row();
  body["total_height"] = answer.total_height();
  if (answer.truncated()) body["next_page_token"] = HexOf(answer.next_page_token());
  return JsonResponse(body);
}

http::Response EventStreamResponse(std::shared_ptr<http::StreamBody> body) {
  http::Response response;
  response.content_type = "text/event-stream";
  response.SetHeader("Cache-Control", "no-cache");
  response.stream = std::move(body);
  return response;
}

http::Response AnswerChanges(const ApiState& state, const http::Request& request, const Caller& caller) {
  const std::string& map_id = request.PathParam("map_id");
  if (Status s = CheckParams(request.params, {"since_version", "cells", "format"}); !s.ok()) return ErrorResponse(s);
  bool with_cells = true;
  if (const auto cells = request.params.Get("cells")) {
    auto value = ParseBoolParam("cells", *cells);
    if (!value.ok()) return ErrorResponse(value.status());
    with_cells = *value;
  }
  const std::optional<std::string> format = request.params.Get("format");
  if (format && *format != "json" && *format != "binary") {
    return ErrorResponse(InvalidArgumentError("format: must be json or binary, got \"" + *format + "\""));
  }
  const ChangeEventForm form = !with_cells                     ? ChangeEventForm::kKeysOnly
                               : format && *format == "binary" ? ChangeEventForm::kPackedCells
                                                               : ChangeEventForm::kJsonCells;
  uint64_t since_version = 0;
  if (const auto since = request.params.Get("since_version")) {
    auto value = ParseUnsignedParam("since_version", *since, std::numeric_limits<uint64_t>::max());
    if (!value.ok()) return ErrorResponse(value.status());
    since_version = *value;
  } else if (const auto last = request.headers.Get("Last-Event-ID")) {
    auto value = ParseUnsignedParam("Last-Event-ID", *last, std::numeric_limits<uint64_t>::max());
    if (!value.ok()) return ErrorResponse(value.status());
    since_version = *value;
  }
  auto map = state.runtime->FindMap(map_id);
  if (!map.ok()) return ErrorResponse(map.status());
  if (state.runtime->shutting_down()) return ErrorResponse(UnavailableError("the server is shutting down"));
  auto ticket = state.streams->Acquire(caller.token);
  if (!ticket.ok()) return ErrorResponse(ticket.status());
  return EventStreamResponse(
      MakeChangeEvents(service::ChangeFeed(*map, *state.runtime, since_version), form, std::move(*ticket)));
}

http::Response AnswerPoses(const ApiState& state, const http::Request& request, const Caller& caller) {
  const std::string& map_id = request.PathParam("map_id");
  if (Status s = CheckParams(request.params, {}); !s.ok()) return ErrorResponse(s);
  auto map = state.runtime->FindMap(map_id);
  if (!map.ok()) return ErrorResponse(map.status());
  if (state.hub == nullptr) return ErrorResponse(UnavailableError("poses are not available"));
  if (state.runtime->shutting_down()) return ErrorResponse(UnavailableError("the server is shutting down"));
  auto ticket = state.streams->Acquire(caller.token);
  if (!ticket.ok()) return ErrorResponse(ticket.status());
  return EventStreamResponse(MakePoseEvents(*map, *state.runtime, *state.hub, std::move(*ticket)));
}

Status OtherMapsRobot(const Caller& caller, const std::string& robot_id) {
  return Status(StatusCode::kPermissionDenied, "authorization: " + caller.principal.Describe() +
                                                   " may not read robot \"" + robot_id + "\" of another map");
}

http::Response AnswerPose(const ApiState& state, const http::Request& request, const Caller& caller) {
  const std::string& robot_id = request.PathParam("robot_id");
  if (Status s = CheckParams(request.params, {"timestamp_s"}); !s.ok()) return ErrorResponse(s);
  if (Status s = ValidateEntityId("robot_id", robot_id); !s.ok()) return ErrorResponse(s);
  std::optional<double> at;
  if (const auto timestamp = request.params.Get("timestamp_s")) {
    at = ParseDouble(*timestamp);
    if (!at) return ErrorResponse(InvalidArgumentError("timestamp_s: not a finite number: \"" + *timestamp + "\""));
  }
  if (state.hub == nullptr) return ErrorResponse(UnavailableError("poses are not available"));
  StatusOr<RobotPose> pose = state.hub->GetPose(robot_id, at);
  if (!pose.ok()) return ErrorResponse(pose.status());
  if (!caller.MayRead(pose->map_id)) return ErrorResponse(OtherMapsRobot(caller, robot_id));
  return JsonResponse(ToJson(PoseToProto(*pose)));
}

// POST /api/v1/maps: {"map_id", "origin": {"lat_deg", "lon_deg", "alt_m"}, "voxel_size_m",
// "max_range_m", "osm_path", "ray_tracing", "road_layer"} (all but map_id optional), as
// AdminService.CreateMap.
StatusOr<NewMap> NewMapOfBody(const std::string& body) {
  StatusOr<json> parsed = ParseJsonRefusingDuplicateKeys(body, /*ignore_comments=*/false);
  if (!parsed.ok()) return InvalidArgumentError("body: " + parsed.status().message());
  json& document = *parsed;
  if (!document.is_object()) return InvalidArgumentError("body: expected a JSON object");
  static const std::set<std::string> kKnown = {"map_id", "origin", "voxel_size_m", "max_range_m", "osm_path",
                                               "ray_tracing", "road_layer"};
  for (const auto& [key, value] : document.items()) {
    if (kKnown.count(key) == 0) return InvalidArgumentError(key + ": unknown field");
  }
  NewMap map;
  if (!document.contains("map_id") || !document["map_id"].is_string()) {
    return InvalidArgumentError("map_id: required string");
  }
  map.map_id = document["map_id"].get<std::string>();
  auto number = [](const json& object, const std::string& key, const std::string& field, bool required,
                   double* out) -> Status {
    if (!object.contains(key)) return required ? InvalidArgumentError(field + ": required number") : Status::Ok();
    if (!object[key].is_number()) return InvalidArgumentError(field + ": expected a number");
    *out = object[key].get<double>();
    return Status::Ok();
  };
  // Optional: a map without one takes the first GNSS fix a robot sends.
  if (document.contains("origin") && !document["origin"].is_null()) {
    const json& origin = document["origin"];
    if (!origin.is_object()) return InvalidArgumentError("origin: expected an object {lat_deg, lon_deg, alt_m} or null");
    for (const auto& [key, value] : origin.items()) {
      if (key != "lat_deg" && key != "lon_deg" && key != "alt_m") {
        return InvalidArgumentError("origin." + key + ": unknown field");
      }
    }
    GeodeticOrigin o;
    MAPSERVER_RETURN_IF_ERROR(number(origin, "lat_deg", "origin.lat_deg", true, &o.lat_deg));
    MAPSERVER_RETURN_IF_ERROR(number(origin, "lon_deg", "origin.lon_deg", true, &o.lon_deg));
    MAPSERVER_RETURN_IF_ERROR(number(origin, "alt_m", "origin.alt_m", false, &o.alt_m));
    map.origin = o;
  }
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
  MAPSERVER_RETURN_IF_ERROR(optional_string("road_layer", &map.road_layer));
  return map;
}

http::Response AnswerCreateMap(const ApiState& state, const http::Request& request) {
  if (Status s = CheckParams(request.params, {}); !s.ok()) return ErrorResponse(s);
  auto new_map = NewMapOfBody(request.body);
  if (!new_map.ok()) return ErrorResponse(new_map.status());
  auto created = state.runtime->CreateMap(*new_map);
  if (!created.ok()) return ErrorResponse(created.status());
  auto handle = state.runtime->FindMap(created->map_id);
  if (!handle.ok()) return ErrorResponse(handle.status());
  return JsonResponse(ToJson(service::MapInfoOf(**handle)), 201);
}

// POST /api/v1/maps/{map}/robots/{robot}/token: a new token (RotateRobotToken), shown once.
http::Response AnswerRotateToken(const ApiState& state, const http::Request& request) {
  if (Status s = CheckParams(request.params, {}); !s.ok()) return ErrorResponse(s);
  auto rotated = state.runtime->RotateRobotToken(request.PathParam("map_id"), request.PathParam("robot_id"));
  if (!rotated.ok()) return ErrorResponse(rotated.status());
  return JsonResponse({{"robot_id", rotated->registration.robot_id},
                       {"map_id", rotated->registration.map_id},
                       {"token", rotated->token}});
}

// DELETE /api/v1/maps/{map}/robots/{robot}: RevokeRobot.
http::Response AnswerRevoke(const ApiState& state, const http::Request& request) {
  if (Status s = CheckParams(request.params, {}); !s.ok()) return ErrorResponse(s);
  if (Status s = state.runtime->RevokeRobot(request.PathParam("map_id"), request.PathParam("robot_id")); !s.ok()) {
    return ErrorResponse(s);
  }
  http::Response response;
  response.status = 204;
  return response;
}

http::Response AnswerRobots(const ApiState& state, const http::Request& request) {
  const std::string& map_id = request.PathParam("map_id");
  if (Status s = CheckParams(request.params, {}); !s.ok()) return ErrorResponse(s);
  auto robots = state.runtime->ListRobots(map_id);
  if (!robots.ok()) return ErrorResponse(robots.status());
  json out = json::array();
  for (const RobotStatus& robot : *robots) {
    json entry = {{"robot_id", robot.registration.robot_id},
                  {"connected", robot.connected},
                  {"last_durable_seq", robot.last_durable_seq},
                  {"pose", nullptr},
                  {"probabilities_sources", json::array()}};
    if (state.hub != nullptr) {
      if (auto pose = state.hub->GetPose(robot.registration.robot_id, std::nullopt); pose.ok()) {
        entry["pose"] = ToJson(PoseToProto(*pose));
      }
      v1::RobotInfo info;
      SourceRunsToProto(state.hub->ProbabilitiesSources(robot.registration.map_id, robot.registration.robot_id), &info);
      for (const v1::ProbabilitiesSourceRun& run : info.probabilities_sources()) {
        entry["probabilities_sources"].push_back(ToJson(run));
      }
    }
    out.push_back(std::move(entry));
  }
  return JsonResponse({{"robots", std::move(out)}});
}

http::Response AnswerTrajectory(const ApiState& state, const http::Request& request, const Caller& caller) {
  const std::string& robot_id = request.PathParam("robot_id");
  if (Status s = CheckParams(request.params, {"max_poses"}); !s.ok()) return ErrorResponse(s);
  if (Status s = ValidateEntityId("robot_id", robot_id); !s.ok()) return ErrorResponse(s);
  uint64_t max_poses = 600;
  if (const auto text = request.params.Get("max_poses")) {
    auto value = ParseUnsignedParam("max_poses", *text, 100000);
    if (!value.ok()) return ErrorResponse(value.status());
    max_poses = *value;
  }
  if (state.hub == nullptr) return ErrorResponse(UnavailableError("poses are not available"));
  json poses = json::array();
  for (const RobotPose& pose : state.hub->PoseHistory(robot_id, static_cast<size_t>(max_poses))) {
    if (!caller.MayRead(pose.map_id)) return ErrorResponse(OtherMapsRobot(caller, robot_id));
    poses.push_back(ToJson(PoseToProto(pose)));
  }
  return JsonResponse({{"robot_id", robot_id}, {"poses", std::move(poses)}});
}

// GET /api/v1/maps/{map}/route?start=X,Y&goal=X,Y&mode=vehicle|foot (map frame [m]).
http::Response AnswerRoute(const ApiState& state, const http::Request& request) {
  const std::string& map_id = request.PathParam("map_id");
  if (Status s = CheckParams(request.params, {"start", "goal", "mode", "max_snap_distance_m"}); !s.ok()) {
    return ErrorResponse(s);
  }
  v1::PlanRouteRequest proto;
  proto.set_map_id(map_id);
  for (const char* field : {"start", "goal"}) {
    const auto text = request.params.Get(field);
    if (!text) return ErrorResponse(InvalidArgumentError(std::string(field) + ": required (x,y in the map frame [m])"));
    auto xy = ParseNumbers(field, *text, 2, "x,y");
    if (!xy.ok()) return ErrorResponse(xy.status());
    v1::Waypoint* waypoint = std::string(field) == "start" ? proto.mutable_start() : proto.mutable_goal();
    waypoint->mutable_position_map_m()->set_x((*xy)[0]);
    waypoint->mutable_position_map_m()->set_y((*xy)[1]);
  }
  if (const auto snap = request.params.Get("max_snap_distance_m")) {
    const std::optional<double> value = ParseDouble(*snap);
    if (!value || *value < 0.0) {
      return ErrorResponse(InvalidArgumentError("max_snap_distance_m: expected a number >= 0 [m], got \"" + *snap + "\""));
    }
    proto.set_max_snap_distance_m(*value);
  }
  const std::string mode = request.params.Get("mode").value_or("vehicle");
  if (mode == "vehicle") {
    proto.set_mode(v1::TRAVEL_MODE_VEHICLE);
  } else if (mode == "foot" || mode == "pedestrian") {
    proto.set_mode(v1::TRAVEL_MODE_PEDESTRIAN);
  } else {
    return ErrorResponse(InvalidArgumentError("mode: must be vehicle or foot, got \"" + mode + "\""));
  }
  auto map = state.runtime->FindMap(map_id);
  if (!map.ok()) return ErrorResponse(map.status());
  v1::PlanRouteResponse answer;
  if (Status s = service::AnswerPlanRoute(**map, proto, state.options.max_snap_distance_m, &answer); !s.ok()) return ErrorResponse(s);
  json polyline_map = json::array();
  json polyline_latlon = json::array();
  for (int i = 0; i < answer.polyline_map_m_size(); ++i) {
    polyline_map.push_back({answer.polyline_map_m(i).x(), answer.polyline_map_m(i).y()});
    if (i < answer.polyline_geodetic_size()) {
      polyline_latlon.push_back({answer.polyline_geodetic(i).lat_deg(), answer.polyline_geodetic(i).lon_deg()});
    }
  }
  return JsonResponse({{"map_id", map_id},
                       {"mode", mode == "pedestrian" ? "foot" : mode},
                       {"length_m", answer.length_m()},
                       {"polyline_map", std::move(polyline_map)},
                       {"polyline_latlon", std::move(polyline_latlon)}});
}

// GET /api/v1/maps/{map}/roads.geojson[?frame=map]: the road network as a GeoJSON
// FeatureCollection of LineStrings ([lon, lat], or [x, y] map-frame metres with frame=map).
http::Response AnswerRoads(const ApiState& state, const http::Request& request) {
  const std::string& map_id = request.PathParam("map_id");
  if (Status s = CheckParams(request.params, {"frame"}); !s.ok()) return ErrorResponse(s);
  const std::string frame = request.params.Get("frame").value_or("wgs84");
  if (frame != "wgs84" && frame != "map") {
    return ErrorResponse(InvalidArgumentError("frame: must be wgs84 or map, got \"" + frame + "\""));
  }
  auto map = state.runtime->FindMap(map_id);
  if (!map.ok()) return ErrorResponse(map.status());
  const auto& roads = (*map)->roads();
  if (roads == nullptr) return ErrorResponse(NotFoundError("map_id: map \"" + map_id + "\" has no road network"));
  const auto projection = (*map)->projection();  // a road network implies an origin
  if (projection == nullptr && frame != "map") {
    return ErrorResponse(FailedPreconditionError("frame: map \"" + map_id + "\" has no origin; ask for frame=map"));
  }
  json features = json::array();
  for (const planning::RoadEdge& edge : roads->graph->edges) {
    json coordinates = json::array();
    for (const Eigen::Vector2d& p : edge.shape_map) {
      if (frame == "map") {
        coordinates.push_back({p.x(), p.y()});
      } else {
        const localization::GeoPoint g = projection->ToGeodetic(Eigen::Vector3d(p.x(), p.y(), 0.0));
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
  http::Response response = JsonResponse({{"type", "FeatureCollection"},
                                          {"frame", frame},
                                          {"attribution", "© OpenStreetMap contributors"},
                                          {"features", std::move(features)}});
  response.content_type = "application/geo+json";
  response.SetHeader("Cache-Control", "max-age=3600");
  return response;
}

// Adapts a handler that needs only the request.
ApiHandler Plain(const std::shared_ptr<ApiState>& state,
                 http::Response (*answer)(const ApiState&, const http::Request&)) {
  return [state, answer](const http::Request& request, const Caller&) { return answer(*state, request); };
}

ApiHandler WithCaller(const std::shared_ptr<ApiState>& state,
                      http::Response (*answer)(const ApiState&, const http::Request&, const Caller&)) {
  return [state, answer](const http::Request& request, const Caller& caller) { return answer(*state, request, caller); };
}

}  // namespace

std::unique_ptr<http::Router> MakeApiRouter(MapRuntime* runtime, IngestHub* hub, const HttpApiOptions& options) {
  auto state = std::make_shared<ApiState>();
  state->runtime = runtime;
  state->hub = hub;
  state->options = options;
  state->streams = std::make_shared<StreamQuota>(options.max_streams, options.max_streams_per_token);
  auto router = std::make_unique<http::Router>();
  http::Router& r = *router;

  AddHealthRoutes(r, options.health);
  const auto get = [&](const char* pattern, ApiHandler handler, std::optional<Access> access = Access::kRead) {
    r.Add("GET", pattern, Route(state, pattern, std::move(handler), access));
  };
  get("/api/v1/maps", WithCaller(state, AnswerMaps));
  get("/api/v1/maps/{map_id}", Plain(state, AnswerMap));
  get("/api/v1/maps/{map_id}/region", Plain(state, AnswerRegion));
  get("/api/v1/maps/{map_id}/costmap", Plain(state, AnswerCostmap));
  get("/api/v1/maps/{map_id}/changes", WithCaller(state, AnswerChanges));
  get("/api/v1/maps/{map_id}/route", Plain(state, AnswerRoute));
  get("/api/v1/maps/{map_id}/roads.geojson", Plain(state, AnswerRoads));
  get("/api/v1/maps/{map_id}/robots", Plain(state, AnswerRobots));
  get("/api/v1/maps/{map_id}/poses", WithCaller(state, AnswerPoses));
  get("/api/v1/robots/{robot_id}/trajectory", WithCaller(state, AnswerTrajectory));
  get("/api/v1/robots/{robot_id}/pose", WithCaller(state, AnswerPose));
  r.Add("POST", "/api/v1/maps", Route(state, "POST /api/v1/maps", Plain(state, AnswerCreateMap), Access::kAdmin));
  r.Add("POST", "/api/v1/maps/{map_id}/robots/{robot_id}/token",
        Route(state, "POST /api/v1/maps/{map_id}/robots/{robot_id}/token", Plain(state, AnswerRotateToken),
              Access::kAdmin));
  r.Add("DELETE", "/api/v1/maps/{map_id}/robots/{robot_id}",
        Route(state, "DELETE /api/v1/maps/{map_id}/robots/{robot_id}", Plain(state, AnswerRevoke), Access::kAdmin));
  // Built once: it never changes while the server runs.
  get("/api/v1/openapi.json",
      [document = OpenApiDocument()](const http::Request&, const Caller&) {
        http::Response response;
        response.content_type = kJsonType;
        response.body = document;
        return response;
      },
      std::nullopt);
  get("/metrics", [state](const http::Request&, const Caller&) {
    http::Response response;
    response.content_type = "text/plain; version=0.0.4; charset=utf-8";
    response.body =
        MetricsText({state->runtime, state->hub, &state->requests, state->options.transport_stats, state->options.cluster});
    return response;
  });

  // Unknown /api/v1 paths are API errors (JSON, counted); everything else is the viewer's.
  const http::Handler unknown = Route(state, "unknown", [](const http::Request& request, const Caller&) {
    return ErrorResponse(NotFoundError("path: no such endpoint: " + request.method + " " + request.path));
  });
  const http::Handler files = options.web_dir.empty() ? http::Handler() : StaticFiles(options.web_dir);
  r.SetFallback([unknown, files](const http::Request& request) {
    if (request.path.rfind("/api/", 0) == 0 || !files) return unknown(request);
    return files(request);
  });
  return router;
}

}  // namespace mapserver::api
