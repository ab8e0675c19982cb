// The road network as a graph in the map frame (thesis ch. 3.4): nodes at junctions and way
// ends, edges along OSM ways with their shape. Built by the OSM import
// (server/core/localization), searched by the route planner (server/core/planning).
// Thread-safety: plain value types; read-only sharing across threads is safe.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <string>
#include <optional>
#include <string_view>
#include <vector>

namespace mapserver::planning {

// Which travellers may use an edge; a bit mask.
enum RoadLayerBits : uint8_t {
  kVehicleLayer = 1,  // highway=motorway..residential/service/unclassified/living_street/…
  kFootLayer = 2,     // footway, cycleway, path, pedestrian, steps, and roads a pedestrian may walk
};

// The layers a localizer's distance field counts, by name (a map's road_layer, issue 20):
// "vehicle", "foot" or "both"; nullopt for another name.
inline std::optional<uint8_t> ParseRoadLayers(std::string_view name) {
  if (name == "vehicle") return uint8_t{kVehicleLayer};
  if (name == "foot") return uint8_t{kFootLayer};
  if (name == "both") return uint8_t{kVehicleLayer | kFootLayer};
  return std::nullopt;
}
inline std::string_view RoadLayersName(uint8_t layers) {
  if (layers == (kVehicleLayer | kFootLayer)) return "both";
  return layers == kFootLayer ? "foot" : "vehicle";
}

struct RoadEdge {
  uint32_t from = 0;  // node index
  uint32_t to = 0;    // node index
  double length_m = 0.0;
  // Vehicles may only go from -> to (OSM oneway=yes / roundabouts; oneway=-1 is stored reversed).
  bool oneway_vehicle = false;
  uint8_t layers = 0;  // RoadLayerBits
  // Polyline from `from` to `to` in the map frame (x east, y north) [m], endpoints included.
  std::vector<Eigen::Vector2d> shape_map;
  int64_t osm_way_id = 0;
  std::string highway;  // OSM highway=* value
  std::string name;     // OSM name, may be empty
};

struct RoadGraph {
  std::vector<Eigen::Vector2d> nodes_map;  // x east, y north [m]
  std::vector<int64_t> node_osm_ids;       // same size as nodes_map
  std::vector<RoadEdge> edges;
};

}  // namespace mapserver::planning
