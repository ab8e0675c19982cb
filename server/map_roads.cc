#include "server/map_roads.h"

#include <spdlog/spdlog.h>

#include <chrono>

namespace mapserver {

StatusOr<std::shared_ptr<const MapRoads>> LoadMapRoads(const std::string& osm_path,
                                                       const localization::GeoPoint& origin,
                                                       uint8_t localization_layers) {
  const auto start = std::chrono::steady_clock::now();
  localization::OsmMapOptions options;
  options.build_foot_field = false;  // only the localizer's layers are needed
  options.localization_layers = localization_layers;
  auto osm = localization::LoadOsmMap(osm_path, origin, options);
  if (!osm.ok()) return Status(osm.status().code(), "osm_path: " + osm.status().message());
  if (osm->network.stats.vehicle_ways == 0) {
    return InvalidArgumentError("osm_path: " + osm_path + " holds no vehicle roads (highway=*)");
  }
  if (localization_layers == planning::kFootLayer && osm->network.stats.foot_ways == 0) {
    return InvalidArgumentError("road_layer: foot, but " + osm_path + " holds no footways");
  }
  auto roads = std::make_shared<MapRoads>(MapRoads{std::move(*osm), nullptr, nullptr});
  roads->graph = std::make_shared<const planning::RoadGraph>(roads->osm.network.graph);
  auto planner = planning::RoutePlanner::Create(roads->graph);
  if (!planner.ok()) return Status(planner.status().code(), "osm_path: road graph: " + planner.status().message());
  roads->planner = std::make_shared<const planning::RoutePlanner>(std::move(*planner));
  const localization::DistanceField& field = *roads->osm.localization_field;
  spdlog::info("road network {}: {} vehicle and {} foot ways, {} nodes, {} edges; distance field of the {} roads "
               "{}x{} at {} m ({:.2f} s)",
               osm_path, roads->osm.network.stats.vehicle_ways, roads->osm.network.stats.foot_ways,
               roads->graph->nodes_map.size(), roads->graph->edges.size(),
               planning::RoadLayersName(localization_layers), field.width(), field.height(),
               field.resolution_m(), std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count());
  return std::shared_ptr<const MapRoads>(std::move(roads));
}

}  // namespace mapserver
