// `mapctl replay` of the same real frames delivered in other layouts, into one running server,
// each into its own map (issue 21): kitti-tracking-0000 frames 54..63 as the tracking layout, as
// a KITTI raw drive (velodyne_points/ + oxts/ + calib_imu_to_velo.txt, made from the same files
// under other names) and as a ROS 1 bag and a ROS 2 bag (sqlite3 storage) CONVERTED by
// client/kitti_to_rosbag.py (and the ROS 2 bag again in MCAP storage). Every frame is acked and the maps are compared cell by cell:
// - raw drive == tracking, exactly;
// - bag == a raw drive written with the bag's calibration, exactly: a TF quaternion holds the
//   nearest rotation to the rounded Tr_imu_to_velo, not the matrix itself, so that is the
//   tracking replay the bag can equal;
// - ROS 2 bags (sqlite3, MCAP) == ROS 1 bag, exactly;
// - bag vs tracking (the rounded calibration): nearly all cells the same (measured, printed).
// The all-static estimator: the inputs are under test, not the dynamics.
#include <gtest/gtest.h>

#include <cstdio>
#include <filesystem>
#include <string>
#include <thread>
#include <utility>

#include "client/map_client.h"
#include "client/replay_source.h"
#include "readers/kitti_tracking.h"
#include "tests/client/kitti_layouts.h"
#include "tests/integration/region_util.h"
#include "tests/integration/server_process.h"
#include "tests/testdata/testdata.h"

namespace mapserver::integration {
namespace {

using namespace ::mapserver::client;  // the client library these tests drive

constexpr int kFirstFrame = 54, kFrames = 10;
constexpr double kHalfWidthM = 100.0;

struct Replayed {
  std::string map_id;
  std::string source;
};

// Replays `source` (the first kFrames frames) into `map_id` with a new robot of that name.
void ReplayInto(const ServerProcess& server, const MapClient& admin, const std::string& map_id,
                const std::string& source, const testdata::TempDir& dir) {
  auto token = admin.RegisterRobot(map_id + "-robot", map_id, RobotRole::kMapper);
  ASSERT_TRUE(token.ok()) << token.status().ToString();
  auto replay = RunProcess(BinPath("mapctl"),
                           {"replay", source, "--robot", map_id + "-robot", "--map", map_id, "--count",
                            std::to_string(kFrames), "--quiet", "--server", server.grpc_target(), "--token", *token},
                           dir.path(), std::chrono::minutes(4));
  ASSERT_TRUE(replay.ok()) << replay.status().ToString();
  ASSERT_TRUE(replay->exit.ExitedWith(0)) << map_id << ": " << replay->exit.ToString() << replay->stderr_text;
  EXPECT_NE(replay->stdout_text.find("acked " + std::to_string(kFrames)), std::string::npos)
      << map_id << ": " << replay->stdout_text;
}

// Cells of `a` that are not in `b` exactly (same centre and values), over both.
size_t DifferingCells(const Region& a, const Region& b) {
  size_t same = 0;
  for (size_t i = 0, j = 0; i < a.cells.size() && j < b.cells.size();) {
    const PackedCell &x = a.cells[i], &y = b.cells[j];
    const auto kx = std::tie(x.center_x_m, x.center_y_m, x.center_z_m);
    const auto ky = std::tie(y.center_x_m, y.center_y_m, y.center_z_m);
    if (kx < ky) {
      ++i;
    } else if (ky < kx) {
      ++j;
    } else {
      same += x == y ? 1 : 0;
      ++i;
      ++j;
    }
  }
  return a.cells.size() + b.cells.size() - 2 * same;
}

TEST(ReplayFormatsTest, TrackingRawDriveAndRosBagsBuildTheSameMap) {
  const testdata::TempDir dir;
  const std::string tracking = testdata::DataPath("kitti-tracking-0000");
  auto sequence = readers::OpenKittiTrackingSequence(tracking);
  ASSERT_TRUE(sequence.ok()) << sequence.status().ToString();
  const std::string raw_drive = testdata::MakeKittiRawDrive(dir.File("raw/2011_09_26"), kFirstFrame, kFrames);

  const std::string bag = dir.File("kitti_0000_converted.bag");
  const std::string ros2_bag = dir.File("kitti_0000_converted_ros2");
  const std::string mcap_bag = dir.File("kitti_0000_converted_mcap");
  for (const auto& [out, format] :
       {std::pair{bag, "ros1"}, std::pair{ros2_bag, "ros2"}, std::pair{mcap_bag, "ros2-mcap --compression zstd"}}) {
    int status = 0;
    const std::string made = testdata::RunShellCommand(std::string(MAPSERVER_ROSBAG_PYTHON) + " " +
                                                           MAPSERVER_KITTI_TO_ROSBAG + " " + tracking + " " + out +
                                                           " --count " + std::to_string(kFrames) + " --format " +
                                                           format + " 2>&1",
                                                       &status);
    ASSERT_EQ(status, 0) << made;
  }
  // The bag's calibration as the replay reads it, written as a raw drive's calib_imu_to_velo.txt.
  auto bag_source = OpenReplaySource(bag, ReplaySourceOptions{});
  ASSERT_TRUE(bag_source.ok()) << bag_source.status().ToString();
  auto bag_frame = (*bag_source)->Read(0);
  ASSERT_TRUE(bag_frame.ok()) << bag_frame.status().ToString();
  const std::string bag_calibrated_drive = testdata::MakeKittiRawDrive(
      dir.File("bagcalib/2011_09_26"), kFirstFrame, kFrames, bag_frame->T_base_sensor.inverse().matrix());

  auto server = ServerProcess::Start(
      dir.path(), TestServerConfig(dir.File("var"), R"("dynamics": {"estimator": "all-static"},
                                                        "limits": {"max_frames_per_s": 1000})"));
  ASSERT_TRUE(server.ok()) << server.status().message();
  const MapClient admin = AdminOf(**server);
  const readers::OxtsRecord& origin = sequence->oxts[kFirstFrame];
  const Replayed maps[] = {
      {"tracking", tracking}, {"raw", raw_drive}, {"bag", bag}, {"bagcalib", bag_calibrated_drive},
      {"ros2bag", ros2_bag}, {"mcapbag", mcap_bag}};
  for (const Replayed& m : maps) {
    MapSpec spec;
    spec.map_id = m.map_id;
    spec.origin = Geodetic{origin.lat_deg, origin.lon_deg, origin.alt_m};
    ASSERT_TRUE(admin.CreateMap(spec).ok()) << m.map_id;
    ReplayInto(**server, admin, m.map_id, m.source, dir);
  }
  std::map<std::string, Region> regions;
  for (const Replayed& m : maps) {
    ASSERT_EQ(WaitForMapVersion(admin, m.map_id, kFrames, std::chrono::seconds(120)), static_cast<uint64_t>(kFrames))
        << m.map_id;
    regions[m.map_id] = CellsAround(admin, m.map_id, kHalfWidthM);
    EXPECT_EQ(regions[m.map_id].map_version, static_cast<uint64_t>(kFrames)) << m.map_id;
  }
  const Region& reference = regions["tracking"];
  ASSERT_GT(reference.cells.size(), 10000u);
  EXPECT_EQ(DifferingCells(regions["raw"], reference), 0u);
  EXPECT_TRUE(regions["raw"].cells == reference.cells) << "raw drive != tracking layout";
  EXPECT_TRUE(regions["bag"].cells == regions["bagcalib"].cells)
      << DifferingCells(regions["bag"], regions["bagcalib"]) << " cells differ";
  EXPECT_TRUE(regions["ros2bag"].cells == regions["bag"].cells)
      << DifferingCells(regions["ros2bag"], regions["bag"]) << " cells differ between the ROS 2 and the ROS 1 bag";
  EXPECT_TRUE(regions["mcapbag"].cells == regions["bag"].cells)
      << DifferingCells(regions["mcapbag"], regions["bag"]) << " cells differ between the MCAP and the ROS 1 bag";
  const size_t differ = DifferingCells(regions["bag"], reference);
  std::printf("replay formats: %zu cells from %d real frames; raw drive differs in %zu, the ROS bag in %zu from the "
              "tracking layout (%zu from the tracking frames with the bag's calibration), the ROS 2 bags (sqlite3, "
              "MCAP) in %zu and %zu from the ROS 1 bag\n",
              reference.cells.size(), kFrames, DifferingCells(regions["raw"], reference), differ,
              DifferingCells(regions["bag"], regions["bagcalib"]), DifferingCells(regions["ros2bag"], regions["bag"]),
              DifferingCells(regions["mcapbag"], regions["bag"]));
  EXPECT_LT(static_cast<double>(differ), 1e-4 * static_cast<double>(reference.cells.size()));
  ASSERT_TRUE((*server)->Stop().ok());
}

// --lidar-odometry: a folder of the real tracking scans 54..73 with no poses at all, replayed into
// a map without an origin: the server takes the odometry the replay computed (the robot maps in
// its own odometry frame), integrates every frame, and its trajectory is that odometry, moving
// as the OXTS says (7.5 m), where without --lidar-odometry every frame sits at the origin.
TEST(ReplayFormatsTest, LidarOdometryMapsAFolderWithoutPoses) {
  const testdata::TempDir dir;
  auto sequence = readers::OpenKittiTrackingSequence(testdata::DataPath("kitti-tracking-0000"));
  ASSERT_TRUE(sequence.ok()) << sequence.status().ToString();
  constexpr int kScans = 20;
  const std::string folder = dir.File("scans");
  std::filesystem::create_directories(folder);
  for (int k = 0; k < kScans; ++k) {
    char name[32];
    std::snprintf(name, sizeof name, "scan_%02d.pcd.xz", k);
    std::filesystem::create_symlink(sequence->ScanPath(kFirstFrame + k), folder + "/" + name);
  }
  auto server = ServerProcess::Start(
      dir.path(), TestServerConfig(dir.File("var"), R"("dynamics": {"estimator": "all-static"},
                                                        "limits": {"max_frames_per_s": 1000})"));
  ASSERT_TRUE(server.ok()) << server.status().message();
  const MapClient admin = AdminOf(**server);
  MapSpec spec;
  spec.map_id = "odom";
  ASSERT_TRUE(admin.CreateMap(spec).ok());
  auto token = admin.RegisterRobot("walker", "odom", RobotRole::kMapper);
  ASSERT_TRUE(token.ok()) << token.status().ToString();
  auto replay = RunProcess(BinPath("mapctl"),
                           {"replay", folder, "--lidar-odometry", "--robot", "walker", "--map", "odom", "--quiet",
                            "--server", (*server)->grpc_target(), "--token", *token},
                           dir.path(), std::chrono::minutes(4));
  ASSERT_TRUE(replay.ok()) << replay.status().ToString();
  ASSERT_TRUE(replay->exit.ExitedWith(0)) << replay->exit.ToString() << replay->stderr_text;
  EXPECT_NE(replay->stdout_text.find("odometry from the scans"), std::string::npos) << replay->stdout_text;
  EXPECT_NE(replay->stdout_text.find("acked " + std::to_string(kScans)), std::string::npos) << replay->stdout_text;
  ASSERT_EQ(WaitForMapVersion(admin, "odom", kScans, std::chrono::seconds(120)), static_cast<uint64_t>(kScans));
  // The last pose may trail the map version by a moment.
  StatusOr<Pose> pose = admin.GetPose("walker");
  for (int tries = 0; tries < 100 && (!pose.ok() || pose->seq < static_cast<uint64_t>(kScans)); ++tries) {
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
    pose = admin.GetPose("walker");
  }
  ASSERT_TRUE(pose.ok()) << pose.status().ToString();
  EXPECT_EQ(pose->seq, static_cast<uint64_t>(kScans));
  // The first frame maps in the odometry frame (the map held nothing); the others are registered
  // against the map of the frames before them.
  EXPECT_EQ(pose->source, PoseSource::kRegistered);
  EXPECT_TRUE(pose->converged);
  const Transform3d truth = sequence->T_velo_a_velo_b(kFirstFrame, kFirstFrame + kScans - 1);
  const double moved_m = pose->T_map_base.translation().norm();
  std::printf("lidar odometry replay: %d real scans without poses, the server's last pose %.2f m from the first "
              "(OXTS: %.2f m)\n", kScans, moved_m, truth.translation().norm());
  EXPECT_NEAR(moved_m, truth.translation().norm(), 1.0);
  ASSERT_TRUE((*server)->Stop().ok());
}

}  // namespace
}  // namespace mapserver::integration
