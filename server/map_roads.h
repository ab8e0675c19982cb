// A map's road network (thesis ch. 3): the OSM ways of its osm_path projected at its geodetic
// origin (localization::LoadOsmMap: LocalCartesian projection, road graph, distance field of the
// vehicle layer for the localizer's sensor model) and the route planner on that graph. Built
// once per map (at creation or start-up) and shared read-only by the pipeline and the queries.
// Thread-safety: immutable after LoadMapRoads.
#pragma once

#include <memory>
#include <string>

#include "server/core/localization/osm_map.h"
#include "server/core/planning/route_planner.h"
#include "common/status.h"

namespace mapserver {

struct MapRoads {
  localization::OsmMap osm;
  std::shared_ptr<const planning::RoadGraph> graph;  // osm.network.graph, shared with the planner
  std::shared_ptr<const planning::RoutePlanner> planner;
};

// Loads `osm_path` (.osm, .osm.pbf, compressed XML) at `origin`; the localizer's distance field
// (osm.localization_field) counts the roads of `localization_layers` (planning::RoadLayerBits).
// Errors name `osm_path`: NOT_FOUND (no file), INVALID_ARGUMENT (unknown format, a file without
// vehicle roads, or without roads of the localization layers), DATA_LOSS (unparsable).
StatusOr<std::shared_ptr<const MapRoads>> LoadMapRoads(const std::string& osm_path,
                                                       const localization::GeoPoint& origin,
                                                       uint8_t localization_layers = planning::kVehicleLayer);

}  // namespace mapserver
