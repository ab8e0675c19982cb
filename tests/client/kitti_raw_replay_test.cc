// A KITTI raw drive as published (velodyne_points/data/*.bin, oxts/, the day's
// calib_imu_to_velo.txt one folder up), made here from the real kitti-tracking-0000 files under
// other names (issue 21): it must read and replay as exactly the same frames as the tracking
// layout, so that a map built from either is the same cell by cell.
#include <gtest/gtest.h>

#include <cstdio>
#include <filesystem>
#include <fstream>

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

}  // namespace
}  // namespace mapserver::client
