#include "server/core/localization/geo_projection.h"

#include <GeographicLib/LocalCartesian.hpp>
#include <cmath>
#include <string>

namespace mapserver::localization {

struct GeoProjection::Impl {
  GeographicLib::LocalCartesian local;
};

StatusOr<GeoProjection> GeoProjection::Create(const GeoPoint& origin) {
  if (!std::isfinite(origin.lat_deg) || !std::isfinite(origin.lon_deg) || !std::isfinite(origin.alt_m)) {
    return InvalidArgumentError("origin: lat/lon/alt must be finite");
  }
  if (std::abs(origin.lat_deg) > 90.0) {
    return InvalidArgumentError("origin.lat_deg: " + std::to_string(origin.lat_deg) + " is outside [-90, 90]");
  }
  if (std::abs(origin.lon_deg) > 180.0) {
    return InvalidArgumentError("origin.lon_deg: " + std::to_string(origin.lon_deg) + " is outside [-180, 180]");
  }
  auto impl = std::make_shared<Impl>(
      Impl{GeographicLib::LocalCartesian(origin.lat_deg, origin.lon_deg, origin.alt_m)});
  return GeoProjection(origin, std::move(impl));
}

Eigen::Vector3d GeoProjection::ToMap(const GeoPoint& p) const {
  Eigen::Vector3d out;
  impl_->local.Forward(p.lat_deg, p.lon_deg, p.alt_m, out.x(), out.y(), out.z());
  return out;
}

Eigen::Vector2d GeoProjection::ToMap2d(double lat_deg, double lon_deg) const {
  return ToMap(GeoPoint{lat_deg, lon_deg, origin_.alt_m}).head<2>();
}

GeoPoint GeoProjection::ToGeodetic(const Eigen::Vector3d& p_map) const {
  GeoPoint g;
  impl_->local.Reverse(p_map.x(), p_map.y(), p_map.z(), g.lat_deg, g.lon_deg, g.alt_m);
  return g;
}

}  // namespace mapserver::localization
