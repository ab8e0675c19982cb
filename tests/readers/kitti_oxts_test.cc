// KITTI raw OXTS: parsing, time stamps, and the devkit pose conversion.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <numbers>

#include "readers/kitti_oxts.h"
#include "tests/readers/readers_test_util.h"
#include "tests/testdata/testdata.h"

namespace mapserver::readers {
namespace {

using testdata::DataPath;

TEST(KittiOxtsTest, Drive0028HasAllRecordsWithTimestamps) {
  StatusOr<std::vector<OxtsRecord>> records =
      ReadKittiOxtsDir(DataPath("gps/kitti_raw_oxts/2011_09_30_drive_0028_oxts"));
  ASSERT_TRUE(records.ok()) << records.status().ToString();
  ASSERT_EQ(records->size(), 5177u);
  // First line of timestamps.txt: 2011-09-30 12:42:41.900998144 (UTC) = 1317386561.900998144.
  EXPECT_NEAR(records->front().timestamp_s, 1317386561.900998, 1e-5);
  EXPECT_NEAR(records->back().timestamp_s, 1317387099.680163, 1e-5);
  for (size_t i = 1; i < records->size(); ++i) {
    ASSERT_GT((*records)[i].timestamp_s, (*records)[i - 1].timestamp_s) << i;
  }
  // data/0000001000.txt, checked field by field against the file.
  const OxtsRecord& r = (*records)[1000];
  EXPECT_DOUBLE_EQ(r.lat_deg, 48.984047446742);
  EXPECT_DOUBLE_EQ(r.lon_deg, 8.3963323040875);
  EXPECT_DOUBLE_EQ(r.alt_m, 149.66079711914);
  EXPECT_DOUBLE_EQ(r.roll_rad, 0.030336);
  EXPECT_DOUBLE_EQ(r.pitch_rad, 0.013092);
  EXPECT_DOUBLE_EQ(r.yaw_rad, 0.2708663267949);
  EXPECT_DOUBLE_EQ(r.vn_mps, 2.6745014534342);
  EXPECT_DOUBLE_EQ(r.vf_mps, 9.5228593000685);
  EXPECT_DOUBLE_EQ(r.az_mps2, 9.5575253590885);
  EXPECT_DOUBLE_EQ(r.wz_radps, -0.30385838969025);
  EXPECT_DOUBLE_EQ(r.wu_radps, -0.30321778260733);
  EXPECT_DOUBLE_EQ(r.pos_accuracy_m, 0.99447373017089);
  EXPECT_DOUBLE_EQ(r.vel_accuracy_mps, 0.094111635837446);
  EXPECT_EQ(r.navstat, 4);
  EXPECT_EQ(r.numsats, 5);
  EXPECT_EQ(r.posmode, 6);
  EXPECT_EQ(r.velmode, 6);
  EXPECT_EQ(r.orimode, 0);
  // timestamps.txt line 1001: 2011-09-30 12:44:25.728948237.
  EXPECT_NEAR(r.timestamp_s, 1317386665.728948, 1e-5);
  // Integer fields written as "-1.00000000000000" in record 0.
  EXPECT_EQ(records->front().posmode, -1);
  // navstat is 4 (RTK) everywhere: 5163 lines write "4", 14 write "4.00000000000000" (the README's
  // "5163 of 5177" counts the text). pos_accuracy: median 0.25 m, max 1.08 m (README).
  std::vector<double> accuracy;
  for (const OxtsRecord& x : *records) {
    EXPECT_EQ(x.navstat, 4);
    accuracy.push_back(x.pos_accuracy_m);
  }
  std::sort(accuracy.begin(), accuracy.end());
  EXPECT_NEAR(accuracy[accuracy.size() / 2], 0.25, 0.01);
  EXPECT_NEAR(accuracy.back(), 1.08, 0.01);
}

TEST(KittiOxtsTest, TimestampIsUtcWithNanoseconds) {
  StatusOr<double> t = ParseKittiTimestamp("1970-01-02 00:00:01.5", "mem", 1, 0);
  ASSERT_TRUE(t.ok());
  EXPECT_DOUBLE_EQ(*t, 86401.5);
  t = ParseKittiTimestamp("2000-02-29 23:59:59.123456789", "mem", 1, 0);
  ASSERT_TRUE(t.ok());
  EXPECT_NEAR(*t, 951868799.123456789, 1e-6);
  EXPECT_FALSE(ParseKittiTimestamp("2001-02-29 00:00:00", "mem", 3, 40).ok());
  const Status bad = ParseKittiTimestamp("2011-09-30 12:4x:41.9", "f.txt", 3, 40).status();
  EXPECT_TRUE(IsErrorNaming(bad, StatusCode::kInvalidArgument, "f.txt", "line 3"));
}

TEST(KittiOxtsTest, DevkitPoseConversion) {
  OxtsRecord a;
  a.lat_deg = 49.0;
  a.lon_deg = 8.4;
  a.alt_m = 110.0;
  OxtsRecord b = a;
  // 0.001 deg further north and east, turned 90° to the left, pitched and rolled.
  b.lat_deg += 0.001;
  b.lon_deg += 0.001;
  b.alt_m += 2.0;
  b.yaw_rad = std::numbers::pi / 2;
  b.pitch_rad = 0.1;
  b.roll_rad = 0.05;
  const OxtsPoses poses = OxtsToPoses({a, b});
  ASSERT_EQ(poses.T_world_imu.size(), 2u);
  EXPECT_DOUBLE_EQ(poses.mercator_scale, std::cos(49.0 * std::numbers::pi / 180.0));
  const double s = poses.mercator_scale;
  EXPECT_NEAR(poses.T_world_imu[0].translation().x(), s * 8.4 * std::numbers::pi * 6378137.0 / 180.0, 1e-6);
  EXPECT_NEAR(poses.T_world_imu[0].translation().y(),
              s * 6378137.0 * std::log(std::tan((90.0 + 49.0) * std::numbers::pi / 360.0)), 1e-6);
  const Eigen::Vector3d d = poses.T_imu0_imu[1].translation();
  // 0.001° of longitude at 49° N is ~73 m, of latitude ~111 m (Mercator scaled by cos(lat0)).
  EXPECT_NEAR(d.x(), 73.0, 1.0);
  EXPECT_NEAR(d.y(), 111.3, 1.5);
  EXPECT_NEAR(d.z(), 2.0, 1e-9);
  EXPECT_TRUE(poses.T_imu0_imu[0].isApprox(Transform3d::Identity(), 1e-12));
  // R = Rz(yaw)·Ry(pitch)·Rx(roll): the forward axis points north and down by the pitch.
  const Eigen::Vector3d forward = poses.T_imu0_imu[1].linear() * Eigen::Vector3d::UnitX();
  EXPECT_NEAR(forward.x(), 0.0, 1e-9);
  EXPECT_NEAR(forward.y(), std::cos(0.1), 1e-9);
  EXPECT_NEAR(forward.z(), -std::sin(0.1), 1e-9);
  const Eigen::Vector3d left = poses.T_imu0_imu[1].linear() * Eigen::Vector3d::UnitY();
  EXPECT_NEAR(left.z(), std::sin(0.05) * std::cos(0.1), 1e-9);  // positive roll: left side up
}

TEST(KittiOxtsTest, VelodynePoseIsImuPoseTimesInverseCalib) {
  Transform3d T_w_imu = Transform3d::Identity();
  T_w_imu.translation() = Eigen::Vector3d(10, 0, 0);
  T_w_imu.linear() = Eigen::AngleAxisd(std::numbers::pi / 2, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  Transform3d T_velo_imu = Transform3d::Identity();
  T_velo_imu.translation() = Eigen::Vector3d(-0.8, 0.3, -0.8);  // KITTI: velo sits above, ahead
  const std::vector<Transform3d> T_w_velo = VelodynePosesFromImuPoses({T_w_imu}, T_velo_imu);
  ASSERT_EQ(T_w_velo.size(), 1u);
  // The Velodyne origin is at +0.8 forward, -0.3 left, +0.8 up of the IMU; rotated by 90°.
  EXPECT_TRUE(T_w_velo[0].translation().isApprox(Eigen::Vector3d(10.3, 0.8, 0.8), 1e-12))
      << T_w_velo[0].translation().transpose();
}

}  // namespace
}  // namespace mapserver::readers
