// Geodetic <-> map frame conversion: the map frame is a local East-North-Up frame anchored at the
// map's geodetic origin (DESIGN §4), computed with GeographicLib's LocalCartesian (WGS84).
// Thread-safety: immutable after construction; copies share the (read-only) projection, so one
// instance may be used from several threads.
#pragma once

#include <Eigen/Core>
#include <memory>

#include "common/status.h"

namespace mapserver::localization {

struct GeoPoint {
  double lat_deg = 0.0;
  double lon_deg = 0.0;
  double alt_m = 0.0;  // height above the WGS84 ellipsoid
};

class GeoProjection {
 public:
  // Errors: INVALID_ARGUMENT when the origin is not finite or outside lat [-90, 90], lon [-180, 180].
  static StatusOr<GeoProjection> Create(const GeoPoint& origin);

  const GeoPoint& origin() const { return origin_; }

  // Map-frame coordinates (x east, y north, z up) [m] of a geodetic point.
  Eigen::Vector3d ToMap(const GeoPoint& p) const;
  // x east, y north [m], ignoring the height (the point is taken at the origin's altitude).
  Eigen::Vector2d ToMap2d(double lat_deg, double lon_deg) const;
  // The geodetic point of map-frame coordinates [m].
  GeoPoint ToGeodetic(const Eigen::Vector3d& p_map) const;

 private:
  struct Impl;
  GeoProjection(GeoPoint origin, std::shared_ptr<const Impl> impl)
      : origin_(origin), impl_(std::move(impl)) {}

  GeoPoint origin_;
  std::shared_ptr<const Impl> impl_;
};

}  // namespace mapserver::localization
