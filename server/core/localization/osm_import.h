// OpenStreetMap import (thesis ch. 2.7, 3.3): `highway=*` ways of an `.osm`, `.osm.pbf` or
// compressed (`.osm.bz2`, `.osm.gz`) file, projected into the map frame and built into the road
// graph of server/core/planning/road_graph.h (nodes at junctions and way ends, one edge per way
// piece between them, with its shape).
// Layers: vehicle roads (motorway … service, living_street) and foot/cycle ways (footway, cycleway,
// path, pedestrian, steps, …, plus the vehicle roads a pedestrian may walk on).
// Thread-safety: free functions without shared state; libosmium is used only in the .cc file.
#pragma once

#include <Eigen/Geometry>
#include <cstdint>
#include <string>
#include <string_view>

#include "server/core/localization/geo_projection.h"
#include "server/core/planning/road_graph.h"
#include "common/status.h"

namespace mapserver::localization {

// Layer bits (planning::RoadLayerBits) of a highway=* value with the way's foot=* tag
// (may be empty). 0 for values that are not travelled ways (proposed, construction, platform, …).
uint8_t HighwayLayers(std::string_view highway, std::string_view foot_tag);

struct OsmImportStats {
  size_t ways_read = 0;         // all ways in the file
  size_t highway_ways = 0;      // ways kept (highway=* with a layer)
  size_t vehicle_ways = 0;      // kept ways on the vehicle layer
  size_t foot_ways = 0;         // kept ways on the foot layer
  size_t oneway_ways = 0;       // vehicle ways that are one-way (incl. roundabouts, oneway=-1)
  size_t reversed_ways = 0;     // oneway=-1 ways (stored reversed)
  size_t nodes_missing = 0;     // way node references without a location in the file (skipped)
};

struct RoadNetwork {
  planning::RoadGraph graph;
  Eigen::AlignedBox2d bounds_map;  // of all edge shapes [m]; empty when there are no edges
  OsmImportStats stats;
};

struct OsmImportOptions {
  // Layers to keep (a mask of planning::RoadLayerBits); ways on none of them are skipped.
  uint8_t layers = planning::kVehicleLayer | planning::kFootLayer;
};

// Reads `path` (format from the file name: .osm, .osm.pbf, .osm.bz2, .osm.gz, …) and projects it
// with `projection`. Errors: NOT_FOUND (no such file), INVALID_ARGUMENT (unknown format),
// DATA_LOSS (the file cannot be parsed); the message names the path.
StatusOr<RoadNetwork> LoadOsmRoadNetwork(const std::string& path, const GeoProjection& projection,
                                         const OsmImportOptions& options = {});

// Length of a polyline [m].
double PolylineLengthM(const std::vector<Eigen::Vector2d>& points);

}  // namespace mapserver::localization
