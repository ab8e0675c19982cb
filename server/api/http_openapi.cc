#include "server/api/http_openapi.h"

#include <nlohmann/json.hpp>

#include "server/api/http_json.h"
#include "server/service/map_queries.h"
#include "server/core/mapping/map_config.h"

namespace mapserver::api {
namespace {

using nlohmann::json;

constexpr const char* kJson = kJsonType;
constexpr const char* kOctetStream = kOctetStreamType;

json QueryParam(const char* name, const char* description, json schema, bool required = false) {
  return {{"name", name}, {"in", "query"}, {"required", required}, {"description", description},
          {"schema", std::move(schema)}};
}

json PathParam(const char* name, const char* description) {
  return {{"name", name}, {"in", "path"}, {"required", true}, {"description", description},
          {"schema", {{"type", "string"}, {"pattern", "^[A-Za-z0-9][A-Za-z0-9_.-]{0,63}$"}}}};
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
          {"has_origin", {{"type", "boolean"}}},
          {"origin", {{"type", "object"},
                      {"nullable", true},
                      {"description", "null while the map has no origin (it takes the first GNSS fix)"},
                      {"properties", {{"lat_deg", number}, {"lon_deg", number}, {"alt_m", number}}}}},
          {"voxel_size_m", number},
          {"max_range_m", number},
          {"block_size_cells", {{"type", "integer"}}},
          {"has_road_network", {{"type", "boolean"}}},
          {"map_version", {{"type", "integer"}}},
          {"created_timestamp_s", number},
          {"ray_tracing", {{"type", "string"}, {"enum", mapping::RayTracingNames()}}},
          {"road_layer", {{"type", "string"}, {"enum", {"vehicle", "foot", "both"}}}}}}}},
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
          {"next_page_token", {{"type", "string"}, {"description", "Present while truncated: pass as page_token for the next page"}}},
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
          {"dominant_type", bytes_grid},
          {"truncated", {{"type", "boolean"}, {"description", "More rows follow this band"}}},
          {"first_row", {{"type", "integer"}, {"description", "Row of the whole grid this band starts at"}}},
          {"total_height", {{"type", "integer"}, {"description", "Rows of the whole grid"}}},
          {"next_page_token", {{"type", "string"}, {"description", "Present while truncated: pass as page_token for the next band"}}}}}}},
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
                                "POSE_SOURCE_LOCALIZED", "POSE_SOURCE_ODOMETRY",
                                "POSE_SOURCE_REGISTERED"}}}},
          {"converged", {{"type", "boolean"}}},
          {"probabilities_source", {{"type", "string"}}}}}}},
  };
  const json map_id = PathParam("map_id", "Id of the map");
  const json page_token = QueryParam(
      "page_token", "next_page_token of the previous page of the same query (hex); absent: the first page",
      {{"type", "string"}, {"pattern", "^[0-9a-f]*$"}});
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
                  {{"type", "integer"}, {"minimum", 0}, {"maximum", service::kMaxLod}, {"default", 0}}),
       QueryParam("min_reflectance", "Only cells with at least this reflectance, in [0, 1]",
                  {{"type", "number"}, {"minimum", 0}, {"maximum", 1}, {"default", 0}}),
       QueryParam("types", "Comma-separated most likely types to return (static, movable, moving); all when absent",
                  {{"type", "string"}}),
       QueryParam("max_cells", "At most this many cells (0: as many as fit the message limit)",
                  {{"type", "integer"}, {"minimum", 0}, {"default", 0}}),
       QueryParam("format", "json, or binary for the packed 32-byte cells (also with Accept: application/octet-stream)",
                  {{"type", "string"}, {"enum", {"json", "binary"}}, {"default", "json"}}),
       page_token},
      Merge({{"200",
              {{"description",
                "The cells in (z, y, x) order. Binary: count records of 32 bytes, little-endian "
                "(float32 center_x_m, center_y_m, center_z_m, reflectance, p_static, p_movable, "
                "p_moving; uint32 last_break_scan), with headers X-Map-Version, X-Cell-Size-M, "
                "X-Cell-Count, X-Truncated, X-Next-Page-Token. At most limits.max_region_cells cells a "
                "page; a truncated page names the next one"},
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
                  {{"type", "number"}, {"minimum", 0}, {"default", 0}}),
       page_token},
      Merge({{"200", JsonResponse("occupancy in percent (255: unknown); dominant_type 0 none, 1 "
                                  "static, 2 movable, 3 moving. A grid over limits.max_costmap_cells "
                                  "comes in bands of whole rows", "Costmap")}},
            ErrorResponses({"400", "404"})));
  paths["/api/v1/maps/{map_id}/changes"]["get"] = Operation(
      "Server-sent events: one `block` event (id = block version, data = {key, version, "
      "cell_size_m, count, cells}) per block changed after since_version, then live changes",
      {map_id,
       QueryParam("since_version", "Only blocks changed after this map version (default: the "
                  "Last-Event-ID header, else 0 = the whole map)",
                  {{"type", "integer"}, {"minimum", 0}}),
       QueryParam("cells", "false: block events carry only {key, version}, not the cells",
                  {{"type", "boolean"}, {"default", true}}),
       QueryParam("format", "binary: the cells as cells_base64, the region answer's packed 32-byte "
                  "records in base64, instead of a cells array of objects",
                  {{"type", "string"}, {"enum", {"json", "binary"}}, {"default", "json"}})},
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
      "voxel_size_m, max_range_m, osm_path, ray_tracing (every_ray or end_cell), road_layer (vehicle, "
      "foot or both: the roads the localizer weighs scans against; needs osm_path)}; all but map_id "
      "optional (without an origin the map takes the first GNSS fix a robot sends; osm_path needs one)",
      json::array(),
      Merge({{"201", JsonResponse("The new map", "MapInfo")}},
            ErrorResponses({"400", "401", "403", "409", "413"})));
  paths["/api/v1/maps/{map_id}/route"]["get"] = Operation(
      "A route on the map's road network (PlanRoute): A* from start to goal, both snapped to the "
      "closest way of the mode",
      {map_id, QueryParam("start", "x,y in the map frame [m]", {{"type", "string"}}, true),
       QueryParam("goal", "x,y in the map frame [m]", {{"type", "string"}}, true),
       QueryParam("mode", "vehicle (respects oneway) or foot", {{"type", "string"}, {"enum", {"vehicle", "foot"}},
                                                                {"default", "vehicle"}}),
       QueryParam("max_snap_distance_m",
                  "Farthest start or goal from a way of the mode [m]; 0 or absent: the server's "
                  "routes.max_snap_distance_m (a larger value is capped at it); beyond: 416 OUT_OF_RANGE",
                  {{"type", "number"}, {"minimum", 0}})},
      Merge({{"200", {{"description", "{map_id, mode, length_m, polyline_map: [[x, y]], polyline_latlon: [[lat, lon]]}"},
                      {"content", {{kJson, {{"schema", {{"type", "object"}}}}}}}}}},
            ErrorResponses({"400", "404", "416"})));
  paths["/api/v1/maps/{map_id}/roads.geojson"]["get"] = Operation(
      "The map's OSM road network as GeoJSON LineStrings (properties highway, name, layer, foot, "
      "oneway, osm_way_id); © OpenStreetMap contributors (ODbL)",
      {map_id, QueryParam("frame", "wgs84 ([lon, lat], default) or map ([x, y] in the map frame [m])",
                          {{"type", "string"}, {"enum", {"wgs84", "map"}}, {"default", "wgs84"}})},
      Merge({{"200", {{"description", "A FeatureCollection"},
                      {"content", {{"application/geo+json", {{"schema", {{"type", "object"}}}}}}}}}},
            ErrorResponses({"400", "404"})));
  paths["/api/v1/maps/{map_id}/robots"]["get"] = Operation(
      "The robots registered on the map, each with its latest pose (null when none yet) and the "
      "sources of its frames' probabilities (runs of frames, oldest first)", {map_id},
      Merge({{"200", {{"description", "{robots: [{robot_id, connected, last_durable_seq, pose, "
                                      "probabilities_sources: [{source, first_seq, last_seq, frames}]}]}"},
                      {"content", {{kJson, {{"schema", {{"type", "object"}}}}}}}}}},
            ErrorResponses({"400", "404"})));
  const json robot_of_map = PathParam("robot_id", "Id of a robot registered on the map");
  paths["/api/v1/maps/{map_id}/robots/{robot_id}/token"]["post"] = Operation(
      "Rotate a robot's token (admin token): the old token stops working at once and the robot's "
      "open ingest session ends; the new token is in this answer only",
      {map_id, robot_of_map},
      Merge({{"200", {{"description", "{robot_id, map_id, token}"},
                      {"content", {{kJson, {{"schema", {{"type", "object"}}}}}}}}}},
            ErrorResponses({"400", "401", "403", "404"})));
  paths["/api/v1/maps/{map_id}/robots/{robot_id}"]["delete"] = Operation(
      "Revoke a robot (admin token): its token stops working and its open ingest session ends; "
      "what it sent stays in the map",
      {map_id, robot_of_map},
      Merge({{"204", {{"description", "Revoked"}}}}, ErrorResponses({"400", "401", "403", "404"})));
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
      "_blocks, _known_cells, _memory_bytes, _resident_blocks, _block_loads_total, _block_evictions_total, "
      "mapserver_block_cache_bytes and _limit_bytes, mapserver_ingest_pending_frames, robots, and "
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


}  // namespace

std::vector<std::string> ApiPaths() {
  std::vector<std::string> paths;
  const json document = OpenApi();
  for (const auto& [path, item] : document["paths"].items()) paths.push_back(path);
  return paths;
}

std::string OpenApiDocument() { return OpenApi().dump(2); }

}  // namespace mapserver::api
