#include "server/core/localization/osm_map.h"

#include <utility>

namespace mapserver::localization {

StatusOr<OsmMap> LoadOsmMap(const std::string& osm_path, const GeoPoint& origin, const OsmMapOptions& options) {
  StatusOr<GeoProjection> projection = GeoProjection::Create(origin);
  if (!projection.ok()) return projection.status();
  StatusOr<RoadNetwork> network = LoadOsmRoadNetwork(osm_path, *projection);
  if (!network.ok()) return network.status();
  DistanceFieldOptions fo;
  fo.resolution_m = options.resolution_m;
  fo.margin_m = options.margin_m;
  fo.bounds_map = options.bounds_map.isEmpty() ? network->bounds_map : options.bounds_map;
  fo.layers = planning::kVehicleLayer;
  StatusOr<DistanceField> vehicle = DistanceField::Build(network->graph, fo);
  if (!vehicle.ok()) return vehicle.status();
  std::shared_ptr<const DistanceField> foot;
  if (options.build_foot_field) {
    fo.layers = planning::kVehicleLayer | planning::kFootLayer;
    StatusOr<DistanceField> f = DistanceField::Build(network->graph, fo);
    if (!f.ok()) return f.status();
    foot = std::make_shared<const DistanceField>(std::move(*f));
  }
  auto vehicle_field = std::make_shared<const DistanceField>(std::move(*vehicle));
  std::shared_ptr<const DistanceField> localization = vehicle_field;
  if (options.localization_layers == (planning::kVehicleLayer | planning::kFootLayer) && foot != nullptr) {
    localization = foot;
  } else if (options.localization_layers != planning::kVehicleLayer) {
    fo.layers = options.localization_layers;
    StatusOr<DistanceField> f = DistanceField::Build(network->graph, fo);
    if (!f.ok()) return f.status();
    localization = std::make_shared<const DistanceField>(std::move(*f));
  }
  return OsmMap{std::move(*projection), std::move(*network), std::move(vehicle_field), std::move(foot),
                std::move(localization)};
}

}  // namespace mapserver::localization
