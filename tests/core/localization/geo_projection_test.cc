// GeoProjection against GeographicLib's geodesic solution for points kilometres apart.
#include "server/core/localization/geo_projection.h"

#include <GeographicLib/Geodesic.hpp>
#include <cmath>
#include <gtest/gtest.h>

namespace mapserver::localization {
namespace {

constexpr double kPi = 3.14159265358979323846;

TEST(GeoProjectionTest, RoundTripAndGeodesicDistanceForPointsKilometresApart) {
  const GeoPoint origin{48.9843, 8.3987, 115.0};  // Karlsruhe, the KITTI drive area
  StatusOr<GeoProjection> proj = GeoProjection::Create(origin);
  ASSERT_TRUE(proj.ok()) << proj.status().ToString();
  const GeographicLib::Geodesic& geod = GeographicLib::Geodesic::WGS84();
  for (double dist_m : {1.0, 500.0, 2000.0, 5000.0, 10000.0}) {
    for (double azi_deg = 0.0; azi_deg < 360.0; azi_deg += 37.0) {
      double lat = 0, lon = 0;
      geod.Direct(origin.lat_deg, origin.lon_deg, azi_deg, dist_m, lat, lon);
      const GeoPoint p{lat, lon, origin.alt_m + 12.5};
      const Eigen::Vector3d p_map = proj->ToMap(p);
      // ENU: the direction from the origin is the geodesic's azimuth (clockwise from north).
      const double azi_map = std::atan2(p_map.x(), p_map.y()) * 180.0 / kPi;
      double diff = std::fmod(azi_map - azi_deg + 540.0, 360.0) - 180.0;
      EXPECT_NEAR(diff, 0.0, 0.05) << dist_m << " m, " << azi_deg << " deg";
      // Horizontal distance equals the geodesic length on the ellipsoid, scaled by (R + h) / R
      // for the height h of the point (the tangent plane touches at the origin's height).
      EXPECT_NEAR(p_map.head<2>().norm(), dist_m * (1.0 + p.alt_m / 6.371e6), 0.005 + 2e-6 * dist_m)
          << dist_m << " m";
      // The surface drops below the tangent plane by about d² / (2R).
      EXPECT_NEAR(p_map.z(), 12.5 - dist_m * dist_m / (2.0 * 6.371e6), 0.02 + 1e-6 * dist_m);
      const GeoPoint back = proj->ToGeodetic(p_map);
      EXPECT_NEAR(back.lat_deg, lat, 1e-9);
      EXPECT_NEAR(back.lon_deg, lon, 1e-9);
      EXPECT_NEAR(back.alt_m, p.alt_m, 1e-4);
      const Eigen::Vector2d p2 = proj->ToMap2d(lat, lon);
      EXPECT_NEAR((p2 - p_map.head<2>()).norm(), 0.0, 1e-3 + 1.1 * dist_m * 12.5 / 6.371e6);
    }
  }
  const Eigen::Vector3d o = proj->ToMap(origin);
  EXPECT_NEAR(o.norm(), 0.0, 1e-9);
}

TEST(GeoProjectionTest, RejectsBadOrigins) {
  EXPECT_EQ(GeoProjection::Create({91.0, 0.0, 0.0}).status().code(), StatusCode::kInvalidArgument);
  EXPECT_EQ(GeoProjection::Create({0.0, 181.0, 0.0}).status().code(), StatusCode::kInvalidArgument);
  EXPECT_EQ(GeoProjection::Create({std::nan(""), 0.0, 0.0}).status().code(), StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace mapserver::localization
