// The ENU map frame of geodetic poses (client/map_frame.h) against GeographicLib's geodesics
// (an independent computation on the WGS84 ellipsoid): positions north and east of the origin,
// the inverse, headings (meridian convergence included), the guard against far origins, and
// the real OXTS records of kitti-tracking-0000 (the frame the probe used).
#include "client/map_frame.h"

#include <GeographicLib/Geodesic.hpp>
#include <gtest/gtest.h>

#include <cmath>
#include <numbers>
#include <string>

#include "readers/kitti_oxts.h"
#include "tests/testdata/testdata.h"

namespace mapserver {
namespace {

using namespace ::mapserver::client;  // the client library these tests drive

constexpr double kDegToRad = std::numbers::pi / 180.0;
// Near the start of kitti-tracking-0000 (frame 54), Karlsruhe.
const Geodetic kOrigin{49.011084857955, 8.4230495106762, 112.93928527832};
// The same place on the ellipsoid: geodesic distances are measured there, and at height h a
// ground distance grows by h / R (1.8 mm per 100 m at 113 m), which the comparisons with
// Geodesic below would otherwise have to undo.
const Geodetic kOriginOnEllipsoid{kOrigin.lat_deg, kOrigin.lon_deg, 0.0};

// The point `distance_m` from `from` along the geodesic that leaves it at `azimuth_deg`
// (clockwise from north), at the same height.
Geodetic Direct(const Geodetic& from, double azimuth_deg, double distance_m) {
  Geodetic to = from;
  GeographicLib::Geodesic::WGS84().Direct(from.lat_deg, from.lon_deg, azimuth_deg, distance_m,
                                          to.lat_deg, to.lon_deg);
  return to;
}

EnuMapFrame FrameAt(const Geodetic& origin) {
  auto frame = EnuMapFrame::AtOrigin(origin);
  EXPECT_TRUE(frame.ok()) << frame.status().ToString();
  return *frame;
}

// Heading of a direction in the x-y plane, counter-clockwise from x (east) [rad].
double HeadingRad(const Eigen::Vector3d& v) { return std::atan2(v.y(), v.x()); }

TEST(EnuMapFrameTest, AFixHundredMetresNorthOrEastOfTheOriginIsOnTheAxis) {
  const EnuMapFrame frame = FrameAt(kOriginOnEllipsoid);
  auto north = frame.ToMap(Direct(kOriginOnEllipsoid, 0.0, 100.0));
  ASSERT_TRUE(north.ok()) << north.status().ToString();
  // The tangent plane: 100 m along the ground is 100 m along y, and the ground lies
  // 100^2 / (2 R) = 0.8 mm below the plane.
  EXPECT_NEAR(north->x(), 0.0, 1e-3);
  EXPECT_NEAR(north->y(), 100.0, 1e-3);
  EXPECT_NEAR(north->z(), 0.0, 1e-3);
  EXPECT_LT(north->z(), 0.0);
  auto east = frame.ToMap(Direct(kOriginOnEllipsoid, 90.0, 100.0));
  ASSERT_TRUE(east.ok());
  EXPECT_NEAR(east->x(), 100.0, 1e-3);
  EXPECT_NEAR(east->y(), 0.0, 1e-3);
  auto up = frame.ToMap({kOriginOnEllipsoid.lat_deg, kOriginOnEllipsoid.lon_deg, kOriginOnEllipsoid.alt_m + 7.0});
  ASSERT_TRUE(up.ok());
  EXPECT_NEAR((*up - Eigen::Vector3d(0, 0, 7.0)).norm(), 0.0, 1e-6);
}

TEST(EnuMapFrameTest, DistanceAndBearingAgreeWithTheGeodesicInverseAndToGeodeticInvertsToMap) {
  const EnuMapFrame frame = FrameAt(kOriginOnEllipsoid);
  const GeographicLib::Geodesic& geodesic = GeographicLib::Geodesic::WGS84();
  for (double azimuth_deg : {0.0, 37.0, 123.0, 200.0, 315.0}) {
    const Geodetic p = Direct(kOriginOnEllipsoid, azimuth_deg, 800.0);
    auto p_map = frame.ToMap(p);
    ASSERT_TRUE(p_map.ok());
    double s12_m = 0.0, azi1_deg = 0.0, azi2_deg = 0.0;
    geodesic.Inverse(kOriginOnEllipsoid.lat_deg, kOriginOnEllipsoid.lon_deg, p.lat_deg, p.lon_deg, s12_m, azi1_deg,
                     azi2_deg);
    EXPECT_NEAR(p_map->head<2>().norm(), s12_m, 0.01) << azimuth_deg;
    // Azimuth is clockwise from north; map headings are counter-clockwise from east.
    const double azimuth_map_deg = std::atan2(p_map->x(), p_map->y()) / kDegToRad;
    EXPECT_NEAR(std::remainder(azimuth_map_deg - azi1_deg, 360.0), 0.0, 1e-4) << azimuth_deg;
    const Geodetic back = frame.ToGeodetic(*p_map);
    EXPECT_NEAR(back.lat_deg, p.lat_deg, 1e-10);
    EXPECT_NEAR(back.lon_deg, p.lon_deg, 1e-10);
    EXPECT_NEAR(back.alt_m, p.alt_m, 1e-6);
  }
}

TEST(EnuMapFrameTest, HeadingsTurnIntoTheOriginFrameByTheMeridianConvergence) {
  const EnuMapFrame frame = FrameAt(kOrigin);
  // 2 km east of the origin a body facing local north (yaw 90 deg).
  const Geodetic fix = Direct(kOrigin, 90.0, 2000.0);
  InsPose pose;
  pose.position = fix;
  pose.yaw_rad = std::numbers::pi / 2.0;
  auto T_map_base = frame.T_map_base(pose);
  ASSERT_TRUE(T_map_base.ok()) << T_map_base.status().ToString();
  const Eigen::Vector3d forward_map = T_map_base->linear() * Eigen::Vector3d::UnitX();
  // Local north there, as the map sees it: the map points of the fix and of a point 1 m north.
  const Eigen::Vector3d north_map =
      *frame.ToMap(Direct(fix, 0.0, 1.0)) - *frame.ToMap(fix);
  EXPECT_NEAR(HeadingRad(forward_map), HeadingRad(north_map), 1e-6);
  // Meridians converge: local north is turned by about dlon * sin(lat) = 3.6e-4 rad here, so a
  // client that copies the INS yaw into the map frame is off by that much.
  const double convergence_rad = HeadingRad(forward_map) - std::numbers::pi / 2.0;
  EXPECT_GT(convergence_rad, 3.0e-4);
  EXPECT_LT(convergence_rad, 4.2e-4);
  EXPECT_NEAR((T_map_base->translation() - *frame.ToMap(fix)).norm(), 0.0, 1e-9);

  // At the origin the rotation is the INS one itself: roll, pitch and yaw in order.
  InsPose at_origin;
  at_origin.position = kOrigin;
  at_origin.roll_rad = 0.02;
  at_origin.pitch_rad = -0.01;
  at_origin.yaw_rad = -1.2;
  auto T_origin = frame.T_map_base(at_origin);
  ASSERT_TRUE(T_origin.ok());
  const Eigen::Matrix3d expected =
      (Eigen::AngleAxisd(-1.2, Eigen::Vector3d::UnitZ()) *
       Eigen::AngleAxisd(-0.01, Eigen::Vector3d::UnitY()) *
       Eigen::AngleAxisd(0.02, Eigen::Vector3d::UnitX()))
          .toRotationMatrix();
  EXPECT_NEAR((T_origin->linear() - expected).norm(), 0.0, 1e-9);
  EXPECT_NEAR(T_origin->translation().norm(), 0.0, 1e-6);
  // Positive pitch tips the front down (OXTS): the forward axis gets a negative z.
  InsPose nose_down = at_origin;
  nose_down.roll_rad = 0.0;
  nose_down.pitch_rad = 0.1;
  EXPECT_LT((frame.T_map_base(nose_down)->linear() * Eigen::Vector3d::UnitX()).z(), -0.09);
}

TEST(EnuMapFrameTest, AnOriginFarFromTheDataIsAFailedPreconditionNamingMapOrigin) {
  const EnuMapFrame atlantic = FrameAt({0.0, 0.0, 0.0});
  auto far = atlantic.ToMap(kOrigin, "oxts");
  ASSERT_FALSE(far.ok());
  EXPECT_EQ(far.status().code(), StatusCode::kFailedPrecondition);
  EXPECT_NE(far.status().message().find("map_origin"), std::string::npos) << far.status().message();
  EXPECT_NE(far.status().message().find("km from the map's origin"), std::string::npos);
  // Within the limit it converts.
  const EnuMapFrame near = FrameAt(kOrigin);
  EXPECT_TRUE(near.ToMap(Direct(kOrigin, 45.0, 90e3)).ok());
  EXPECT_FALSE(near.ToMap(Direct(kOrigin, 45.0, 110e3)).ok());
  // Bad input names its field.
  auto bad = EnuMapFrame::AtOrigin({91.0, 0.0, 0.0}, "session_accepted.map_origin");
  ASSERT_FALSE(bad.ok());
  EXPECT_NE(bad.status().message().find("session_accepted.map_origin.lat_deg"), std::string::npos);
  InsPose nan_yaw;
  nan_yaw.position = kOrigin;
  nan_yaw.yaw_rad = std::nan("");
  auto nan_pose = near.T_map_base(nan_yaw, "oxts");
  ASSERT_FALSE(nan_pose.ok());
  EXPECT_NE(nan_pose.status().message().find("oxts.yaw_rad"), std::string::npos);
}

TEST(EnuMapFrameTest, SetPoseFromInsFillsTheFixAndTheSensorPose) {
  const EnuMapFrame frame = FrameAt(kOrigin);
  IngestFrame ingest;
  ingest.T_base_sensor.translation() = Eigen::Vector3d(0.8, 0.0, 1.7);
  InsPose pose;
  pose.position = Direct(kOrigin, 0.0, 50.0);
  pose.yaw_rad = std::numbers::pi;  // facing west
  ASSERT_TRUE(SetPoseFromIns(frame, pose, 0.4, &ingest).ok());
  ASSERT_TRUE(ingest.T_map_sensor.has_value());
  ASSERT_TRUE(ingest.gnss.has_value());
  EXPECT_DOUBLE_EQ(ingest.gnss->position.lat_deg, pose.position.lat_deg);
  EXPECT_DOUBLE_EQ(ingest.gnss->horizontal_stddev_m, 0.4);
  // The sensor 0.8 m ahead of a west-facing body 50 m north: x = -0.8, y = 50, z = 1.7.
  EXPECT_NEAR((ingest.T_map_sensor->translation() - Eigen::Vector3d(-0.8, 50.0, 1.7)).norm(), 0.0,
              2e-3);
  EXPECT_EQ(SetPoseFromIns(frame, pose, 0.0, &ingest).code(), StatusCode::kInvalidArgument);
}

// The real OXTS records of the tracking sequence: in the ENU frame at frame 54's fix, frame 54
// is at the origin with its OXTS yaw (-26 deg) as its heading. (The devkit frame of the first
// record, which replays used to send, is turned against ENU by record 0's yaw, -70 deg.)
TEST(EnuMapFrameTest, RealOxtsPosesInTheFrameAtFrame54) {
  auto records = readers::ReadKittiOxtsDir(
      testdata::DataPath("kitti-tracking-0000/oxts_2011_09_26_drive_0005"));
  ASSERT_TRUE(records.ok()) << records.status().ToString();
  ASSERT_EQ(records->size(), 154u);
  const readers::OxtsRecord& r54 = (*records)[54];
  const EnuMapFrame frame = FrameAt({r54.lat_deg, r54.lon_deg, r54.alt_m});
  const auto pose_of = [](const readers::OxtsRecord& r) {
    return InsPose{{r.lat_deg, r.lon_deg, r.alt_m}, r.roll_rad, r.pitch_rad, r.yaw_rad};
  };
  auto T54 = frame.T_map_base(pose_of(r54));
  ASSERT_TRUE(T54.ok());
  EXPECT_LT(T54->translation().norm(), 1e-6);
  EXPECT_NEAR(HeadingRad(T54->linear() * Eigen::Vector3d::UnitX()), r54.yaw_rad, 1e-6);
  // Every record's position converts back to its own fix, and the distance to frame 54 is the
  // geodesic one.
  const GeographicLib::Geodesic& geodesic = GeographicLib::Geodesic::WGS84();
  for (const readers::OxtsRecord& r : *records) {
    auto T = frame.T_map_base(pose_of(r));
    ASSERT_TRUE(T.ok());
    const Geodetic back = frame.ToGeodetic(T->translation());
    double s12_m = 0.0;
    geodesic.Inverse(back.lat_deg, back.lon_deg, r.lat_deg, r.lon_deg, s12_m);
    EXPECT_LT(s12_m, 1e-6);
    double from_origin_m = 0.0;
    geodesic.Inverse(r54.lat_deg, r54.lon_deg, r.lat_deg, r.lon_deg, from_origin_m);
    EXPECT_NEAR(T->translation().head<2>().norm(), from_origin_m, 0.01);
  }
}

}  // namespace
}  // namespace mapserver
