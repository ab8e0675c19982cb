// A KITTI raw drive as published (velodyne_points/data/*.bin, oxts/, the day's
// calib_imu_to_velo.txt one folder up), made here from the real kitti-tracking-0000 files under
// other names (issue 21): it must read and replay as exactly the same frames as the tracking
// layout, so that a map built from either is the same cell by cell.
#include <gtest/gtest.h>

#include <cstdio>
#include <filesystem>
#include <fstream>

#include "edge/lidar_odometry_source.h"
#include "client/map_frame.h"
#include "client/replay_source.h"
#include "readers/kitti_tracking.h"
#include "readers/kitti_velodyne.h"
#include "tests/client/kitti_layouts.h"
#include "tests/testdata/testdata.h"

namespace mapserver::client {
namespace {

namespace fs = std::filesystem;
constexpr int kFirstFrame = 54, kFrames = 5;

std::string MakeRawDrive(const std::string& day) { return testdata::MakeKittiRawDrive(day, kFirstFrame, kFrames); }

TEST(KittiRawReplayTest, ARawDriveReplaysAsTheSameFramesAsTheTrackingLayout) {
  const testdata::TempDir dir;
  const std::string drive = MakeRawDrive(dir.File("2011_09_26"));
  auto raw = OpenReplaySource(drive, ReplayPoses::kAuto);
  ASSERT_TRUE(raw.ok()) << raw.status().ToString();
  auto tracking = OpenReplaySource(testdata::DataPath("kitti-tracking-0000"), ReplayPoses::kAuto);
  ASSERT_TRUE(tracking.ok()) << tracking.status().ToString();
  EXPECT_EQ((*raw)->Describe().rfind("KITTI raw drive 2011_09_26_drive_0005_sync (5 scans), poses provided", 0), 0u)
      << (*raw)->Describe();
  ASSERT_EQ((*raw)->size(), static_cast<size_t>(kFrames));
  EXPECT_EQ((*raw)->pose_frame(), ReplayPoseFrame::kMapEnu);
  for (size_t i = 0; i < static_cast<size_t>(kFrames); ++i) {
    auto a = (*raw)->Read(i);
    auto b = (*tracking)->Read(i);  // the tracking layout's first frame is 54 too
    ASSERT_TRUE(a.ok()) << a.status().ToString();
    ASSERT_TRUE(b.ok()) << b.status().ToString();
    ASSERT_EQ(a->scan.points_sensor.size(), b->scan.points_sensor.size()) << i;
    for (size_t p = 0; p < a->scan.points_sensor.size(); ++p) {
      ASSERT_EQ(a->scan.points_sensor[p].x, b->scan.points_sensor[p].x);
      ASSERT_EQ(a->scan.points_sensor[p].intensity, b->scan.points_sensor[p].intensity);
    }
    EXPECT_EQ(a->scan.timestamp_s, b->scan.timestamp_s);
    ASSERT_TRUE(a->T_map_sensor && b->T_map_sensor);
    EXPECT_TRUE(a->T_map_sensor->isApprox(*b->T_map_sensor, 1e-12)) << i;
    EXPECT_TRUE(a->T_odom_base.isApprox(b->T_odom_base, 1e-12)) << i;
    EXPECT_TRUE(a->T_base_sensor.isApprox(b->T_base_sensor, 1e-12)) << i;
    ASSERT_TRUE(a->gnss && b->gnss);
    EXPECT_EQ(a->gnss->position.lat_deg, b->gnss->position.lat_deg);
  }
}

TEST(KittiRawReplayTest, ARawDriveWithoutItsCalibrationSaysWhatIsMissing) {
  const testdata::TempDir dir;
  const std::string drive = MakeRawDrive(dir.File("2011_09_26"));
  fs::remove(dir.File("2011_09_26/calib_imu_to_velo.txt"));
  auto raw = OpenReplaySource(drive, ReplayPoses::kAuto);
  ASSERT_FALSE(raw.ok());
  EXPECT_EQ(raw.status().code(), StatusCode::kNotFound);
  EXPECT_NE(raw.status().message().find("calib_imu_to_velo.txt"), std::string::npos) << raw.status().message();
}

TEST(KittiRawReplayTest, LabelledScanLoaderTakesARawDriveWithNoGroundTruth) {
  const testdata::TempDir dir;
  const std::string drive = MakeRawDrive(dir.File("2011_09_26"));
  auto seq = readers::OpenKittiDrive(drive);
  ASSERT_TRUE(seq.ok()) << seq.status().ToString();
  EXPECT_TRUE(seq->raw_layout);
  EXPECT_FALSE(seq->has_labels);
  EXPECT_EQ(seq->scan_frames, (std::vector<int>{54, 55, 56, 57, 58}));
}

// A folder of PCDs with a poses.txt (KITTI poses format, the sensor at its first scan): made from
// the real tracking frames 54..56 under other names, poses from their OXTS.
TEST(KittiRawReplayTest, APcdFolderWithPosesSendsThemInItsOwnFrame) {
  const testdata::TempDir dir;
  const std::string tracking = testdata::DataPath("kitti-tracking-0000");
  auto seq = readers::OpenKittiTrackingSequence(tracking);
  ASSERT_TRUE(seq.ok()) << seq.status().ToString();
  const std::string folder = dir.File("scans");
  fs::create_directories(folder);
  std::ofstream poses(folder + "/poses.txt");
  for (int k = 0; k < 3; ++k) {
    fs::create_symlink(seq->ScanPath(54 + k), folder + "/scan_" + std::to_string(k) + ".pcd.xz");
    const Eigen::Matrix4d m = seq->T_velo_a_velo_b(54, 54 + k).matrix();
    char v[40];
    for (int r = 0; r < 3; ++r) {
      for (int c = 0; c < 4; ++c) poses << (std::snprintf(v, sizeof v, "%s%.17g", r + c == 0 ? "" : " ", m(r, c)), v);
    }
    poses << "\n";
  }
  poses.close();
  auto source = OpenReplaySource(folder, ReplayPoses::kAuto);
  ASSERT_TRUE(source.ok()) << source.status().ToString();
  EXPECT_EQ((*source)->pose_frame(), ReplayPoseFrame::kSourceFrame);
  EXPECT_NE((*source)->Describe().find("poses provided (poses.txt"), std::string::npos) << (*source)->Describe();
  auto frame = (*source)->Read(2);
  ASSERT_TRUE(frame.ok()) << frame.status().ToString();
  ASSERT_TRUE(frame->T_map_sensor.has_value());
  EXPECT_TRUE(frame->T_map_sensor->isApprox(seq->T_velo_a_velo_b(54, 56), 1e-12));
  EXPECT_GT(frame->T_map_sensor->translation().norm(), 0.5);  // the car moved 0.85 m in the 0.2 s
  auto odometry_only = OpenReplaySource(folder, ReplayPoses::kOdometry);
  ASSERT_TRUE(odometry_only.ok());
  EXPECT_FALSE((*odometry_only)->Read(2)->T_map_sensor.has_value());
  EXPECT_TRUE((*odometry_only)->Read(2)->T_odom_base.isApprox(seq->T_velo_a_velo_b(54, 56), 1e-12));

  fs::remove(folder + "/scan_2.pcd.xz");
  auto mismatch = OpenReplaySource(folder, ReplayPoses::kAuto);
  ASSERT_FALSE(mismatch.ok());
  EXPECT_NE(mismatch.status().message().find("3 poses for 2 PCD files"), std::string::npos) << mismatch.status().message();
}

// A folder of PCDs with a poses.csv of ENU poses at a georeference (readers/enu_trajectory_csv.h):
// the real tracking frames 54..56 linked under other names, their OXTS poses of the sensor written
// as ENU at frame 54's fix. The replay converts them back into the map's frame: the same
// T_map_sensor as the tracking layout's, and the CSV's times as the frames'.
TEST(KittiRawReplayTest, APcdFolderWithEnuPosesCsvSendsThemInTheMapFrame) {
  const testdata::TempDir dir;
  const std::string tracking_root = testdata::DataPath("kitti-tracking-0000");
  auto seq = readers::OpenKittiTrackingSequence(tracking_root);
  ASSERT_TRUE(seq.ok()) << seq.status().ToString();
  auto tracking = OpenReplaySource(tracking_root, ReplayPoses::kAuto);
  ASSERT_TRUE(tracking.ok());
  const Geodetic origin = *(*tracking)->FixOf(0);
  auto enu = EnuMapFrame::AtOrigin(origin);
  ASSERT_TRUE(enu.ok());
  const std::string folder = dir.File("scans");
  fs::create_directories(folder);
  std::ofstream csv(folder + "/poses.csv");
  char line[256];
  std::snprintf(line, sizeof line, "# origin: %.12f, %.12f, %.6f\n", origin.lat_deg, origin.lon_deg, origin.alt_m);
  csv << line << "t_s,x_m,y_m,z_m,qx,qy,qz,qw\n";
  for (int k = 0; k < 3; ++k) {
    fs::create_symlink(seq->ScanPath(54 + k), folder + "/scan_" + std::to_string(k) + ".pcd.xz");
    auto frame = (*tracking)->ReadInMap(static_cast<size_t>(k), &*enu);
    ASSERT_TRUE(frame.ok() && frame->T_map_sensor);
    const Eigen::Quaterniond q(frame->T_map_sensor->linear());
    const Eigen::Vector3d t = frame->T_map_sensor->translation();
    std::snprintf(line, sizeof line, "%.6f,%.17g,%.17g,%.17g,%.17g,%.17g,%.17g,%.17g\n", 1000.0 + 0.1 * k, t.x(), t.y(),
                  t.z(), q.x(), q.y(), q.z(), q.w());
    csv << line;
  }
  csv.close();
  auto source = OpenReplaySource(folder, ReplayPoses::kAuto);
  ASSERT_TRUE(source.ok()) << source.status().ToString();
  EXPECT_EQ((*source)->pose_frame(), ReplayPoseFrame::kMapEnu);
  EXPECT_NE((*source)->Describe().find("poses provided (poses.csv, ENU at its origin"), std::string::npos)
      << (*source)->Describe();
  // FixOf: the geodetic point of the sensor's pose (the CSV's poses are the sensor's).
  ASSERT_TRUE((*source)->FixOf(0).has_value());
  const Geodetic sensor0 = enu->ToGeodetic((*tracking)->ReadInMap(0, &*enu)->T_map_sensor->translation());
  EXPECT_NEAR((*source)->FixOf(0)->lat_deg, sensor0.lat_deg, 1e-11);
  EXPECT_NEAR((*source)->FixOf(0)->lon_deg, sensor0.lon_deg, 1e-11);
  for (size_t k = 0; k < 3; ++k) {
    auto a = (*source)->ReadInMap(k, &*enu);
    auto b = (*tracking)->ReadInMap(k, &*enu);
    ASSERT_TRUE(a.ok()) << a.status().ToString();
    ASSERT_TRUE(a->T_map_sensor && b->T_map_sensor);
    EXPECT_LT((a->T_map_sensor->translation() - b->T_map_sensor->translation()).norm(), 1e-6) << k;
    // The tracking rotation carries the rounded Tr_imu_to_velo (not quite a rotation); a
    // quaternion holds the nearest rotation.
    EXPECT_LT((a->T_map_sensor->linear() - b->T_map_sensor->linear()).norm(), 1e-6) << k;
    EXPECT_DOUBLE_EQ(a->scan.timestamp_s, 1000.0 + 0.1 * static_cast<double>(k));
    EXPECT_FALSE(a->gnss.has_value());
  }

  // Without the origin line the same rows are poses in the CSV's own frame.
  std::ifstream in(folder + "/poses.csv");
  std::string first, rest, l;
  std::getline(in, first);
  while (std::getline(in, l)) rest += l + "\n";
  in.close();
  std::ofstream(folder + "/poses.csv") << rest;
  auto own = OpenReplaySource(folder, ReplayPoses::kAuto);
  ASSERT_TRUE(own.ok()) << own.status().ToString();
  EXPECT_EQ((*own)->pose_frame(), ReplayPoseFrame::kSourceFrame);
  EXPECT_FALSE((*own)->FixOf(0).has_value());

  std::ofstream(folder + "/poses.txt") << "1 0 0 0 0 1 0 0 0 0 1 0\n";
  auto both = OpenReplaySource(folder, ReplayPoses::kAuto);
  ASSERT_FALSE(both.ok());
  EXPECT_NE(both.status().message().find("both poses.txt and poses.csv"), std::string::npos);
}

// --lidar-odometry on a PCD folder without poses (the real tracking frames 54..73 under other
// names): the odometry the replay sends follows the OXTS motion, where the folder alone gives none.
TEST(KittiRawReplayTest, LidarOdometryGivesAFolderWithoutPosesItsMotion) {
  const testdata::TempDir dir;
  auto seq = readers::OpenKittiTrackingSequence(testdata::DataPath("kitti-tracking-0000"));
  ASSERT_TRUE(seq.ok()) << seq.status().ToString();
  const std::string folder = dir.File("scans");
  fs::create_directories(folder);
  constexpr int kScans = 20;
  for (int k = 0; k < kScans; ++k) {
    char name[32];
    std::snprintf(name, sizeof name, "scan_%02d.pcd.xz", k);
    fs::create_symlink(seq->ScanPath(54 + k), folder + "/" + name);
  }
  auto plain = OpenReplaySource(folder, ReplayPoses::kAuto);
  ASSERT_TRUE(plain.ok()) << plain.status().ToString();
  EXPECT_TRUE((*plain)->Read(kScans - 1)->T_odom_base.isApprox(Transform3d::Identity()));
  auto source = edge::WithLidarOdometry(std::move(*plain));
  EXPECT_NE(source->Describe().find("odometry from the scans"), std::string::npos);
  // Out of order on purpose: the last frame first registers every one before it.
  auto last = source->Read(kScans - 1);
  ASSERT_TRUE(last.ok()) << last.status().ToString();
  const Transform3d truth = seq->T_velo_a_velo_b(54, 54 + kScans - 1);
  EXPECT_GT(truth.translation().norm(), 7.0);
  // Measured 0.70 m of 7.5 m against the OXTS poses (mapeval lidar-odometry: 5.2 % over the drive);
  // no odometry at all would be 7.5 m off.
  EXPECT_LT((last->T_odom_base.translation() - truth.translation()).norm(), 1.0)
      << last->T_odom_base.translation().transpose() << " vs " << truth.translation().transpose();
  EXPECT_LT(Eigen::AngleAxisd((truth.inverse() * last->T_odom_base).linear()).angle(), 0.01);
  auto fifth = source->Read(4);
  ASSERT_TRUE(fifth.ok());
  EXPECT_LT((fifth->T_odom_base.translation() - seq->T_velo_a_velo_b(54, 58).translation()).norm(), 0.3);
}

}  // namespace
}  // namespace mapserver::client
