// One call for a map's OSM road network: projection at the map's geodetic origin, the imported
// road graph and the two distance fields of the sensor model (vehicle layer; vehicle + foot layer,
// for sidewalk robots). What the server keeps per map and hands to MakeLocalizer.
// Memory: 4 bytes per field cell; at 0.5 m a 3 km × 3 km extract takes ~144 MB per field, so pass
// bounds_map (e.g. the map's area) for large extracts.
// Thread-safety: the result is immutable; share the fields read-only across robots.
#pragma once

#include <memory>
#include <string>

#include "server/core/localization/distance_field.h"
#include "server/core/localization/geo_projection.h"
#include "server/core/localization/osm_import.h"
#include "common/status.h"

namespace mapserver::localization {

struct OsmMapOptions {
  double resolution_m = 0.5;
  double margin_m = 50.0;
  Eigen::AlignedBox2d bounds_map;  // empty: the bounds of the road network
  bool build_foot_field = true;    // also the vehicle + foot field
  // The roads of localization_field (planning::RoadLayerBits): a sidewalk robot weighs its scans
  // against footways, a car against vehicle roads.
  uint8_t localization_layers = planning::kVehicleLayer;
};

struct OsmMap {
  GeoProjection projection;
  RoadNetwork network;
  std::shared_ptr<const DistanceField> vehicle_field;       // planning::kVehicleLayer
  std::shared_ptr<const DistanceField> vehicle_foot_field;  // kVehicleLayer | kFootLayer; null if not built
  std::shared_ptr<const DistanceField> localization_field;  // OsmMapOptions::localization_layers
};

// Errors: those of GeoProjection::Create, LoadOsmRoadNetwork and DistanceField::Build.
StatusOr<OsmMap> LoadOsmMap(const std::string& osm_path, const GeoPoint& origin, const OsmMapOptions& options = {});

}  // namespace mapserver::localization
