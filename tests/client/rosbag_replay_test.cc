// ROS 1 bags as replay sources (issue 21):
// - a bag CONVERTED from the real kitti-tracking-0000 frames by client/kitti_to_rosbag.py reads
//   as the same frames as the tracking layout (points and stamps exactly; poses to the precision
//   a TF quaternion holds of the rounded KITTI calibration), with /tf or nav_msgs/Odometry;
// - SYNTHETIC bags (tests/client/make_synthetic_bags.py) for what the KITTI bag lacks: FLOAT64
//   coordinates, NaN returns, rings, odometry at other stamps (interpolated, held, left out),
//   and the errors that name the flag to set.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdlib>
#include <fstream>
#include <string>

#include "client/replay_source.h"
#include "readers/rosbag/ros_bag.h"
#include "tests/testdata/testdata.h"

namespace mapserver::client {
namespace {

constexpr int kFrames = 5;

// Runs `command` and fails the test unless it exits 0.
void Run(const std::string& command) {
  int status = 0;
  const std::string output = testdata::RunShellCommand(command + " 2>&1", &status);
  ASSERT_EQ(status, 0) << command << "\n" << output;
}

std::string KittiBag(const testdata::TempDir& dir, const std::string& odometry) {
  const std::string bag = dir.File("kitti_" + odometry + ".bag");
  Run(std::string(MAPSERVER_ROSBAG_PYTHON) + " " + MAPSERVER_KITTI_TO_ROSBAG + " " +
      testdata::DataPath("kitti-tracking-0000") + " " + bag + " --count " + std::to_string(kFrames) +
      " --odometry " + odometry);
  return bag;
}

std::string SyntheticBags(const testdata::TempDir& dir) {
  Run(std::string(MAPSERVER_ROSBAG_PYTHON) + " " + MAPSERVER_SYNTHETIC_BAGS + " " + dir.path());
  return dir.path();
}

StatusOr<std::unique_ptr<ReplaySource>> OpenBag(const std::string& path, ReplayPoses poses = ReplayPoses::kAuto,
                                                RosBagInputs inputs = {}) {
  ReplaySourceOptions options;
  options.poses = poses;
  options.bag = std::move(inputs);
  return OpenReplaySource(path, options);
}

TEST(RosBagReplayTest, AConvertedKittiBagReadsAsTheTrackingFrames) {
  const testdata::TempDir dir;
  const std::string tf_bag = KittiBag(dir, "tf");
  const std::string odom_bag = KittiBag(dir, "odom");
  auto tracking = OpenReplaySource(testdata::DataPath("kitti-tracking-0000"), ReplayPoses::kAuto);
  ASSERT_TRUE(tracking.ok()) << tracking.status().ToString();
  auto bag = OpenBag(tf_bag);
  ASSERT_TRUE(bag.ok()) << bag.status().ToString();
  auto odom = OpenBag(odom_bag);
  ASSERT_TRUE(odom.ok()) << odom.status().ToString();
  EXPECT_EQ((*bag)->Describe().rfind("ROS bag kitti_tf.bag (5 scans of /kitti/velo/pointcloud, frame velo_link), "
                                     "poses provided (/kitti/oxts/gps/fix + /kitti/oxts/imu",
                                     0),
            0u)
      << (*bag)->Describe();
  EXPECT_NE((*bag)->Describe().find("odometry /tf (world -> imu_link), base frame imu_link"), std::string::npos);
  EXPECT_NE((*odom)->Describe().find("odometry /kitti/oxts/odom (world -> imu_link)"), std::string::npos)
      << (*odom)->Describe();
  ASSERT_EQ((*bag)->size(), static_cast<size_t>(kFrames));
  EXPECT_EQ((*bag)->pose_frame(), ReplayPoseFrame::kMapEnu);

  double max_pose_diff = 0.0;
  for (size_t i = 0; i < static_cast<size_t>(kFrames); ++i) {
    auto a = (*bag)->Read(i);
    auto b = (*tracking)->Read(i);
    auto c = (*odom)->Read(i);
    ASSERT_TRUE(a.ok()) << a.status().ToString();
    ASSERT_TRUE(b.ok()) << b.status().ToString();
    ASSERT_TRUE(c.ok()) << c.status().ToString();
    ASSERT_EQ(a->scan.points_sensor.size(), b->scan.points_sensor.size()) << i;
    for (size_t p = 0; p < a->scan.points_sensor.size(); ++p) {
      ASSERT_EQ(a->scan.points_sensor[p].x, b->scan.points_sensor[p].x) << i << " " << p;
      ASSERT_EQ(a->scan.points_sensor[p].y, b->scan.points_sensor[p].y);
      ASSERT_EQ(a->scan.points_sensor[p].z, b->scan.points_sensor[p].z);
      ASSERT_EQ(a->scan.points_sensor[p].intensity, b->scan.points_sensor[p].intensity);
    }
    // The bag holds the OXTS stamp's nanoseconds; the tracking reader sums its decimal digits.
    EXPECT_NEAR(a->scan.timestamp_s, b->scan.timestamp_s, 1e-6) << i;
    // Tr_imu_velo is rounded to 7 digits (not quite a rotation); a TF quaternion holds the
    // nearest rotation.
    EXPECT_TRUE(a->T_base_sensor.isApprox(b->T_base_sensor, 1e-5)) << i;
    EXPECT_TRUE(a->T_odom_base.isApprox(b->T_odom_base, 1e-9)) << i;
    EXPECT_TRUE(c->T_odom_base.isApprox(a->T_odom_base, 1e-12)) << i;
    ASSERT_TRUE(a->T_map_sensor && b->T_map_sensor);
    EXPECT_LT((a->T_map_sensor->translation() - b->T_map_sensor->translation()).norm(), 1e-6) << i;
    max_pose_diff = std::max(max_pose_diff, (a->T_map_sensor->linear() - b->T_map_sensor->linear()).norm());
    ASSERT_TRUE(a->gnss && b->gnss);
    EXPECT_EQ(a->gnss->position.lat_deg, b->gnss->position.lat_deg);
    EXPECT_EQ(a->gnss->position.lon_deg, b->gnss->position.lon_deg);
    EXPECT_NEAR(a->gnss->horizontal_stddev_m, b->gnss->horizontal_stddev_m, 1e-12);
  }
  EXPECT_LT(max_pose_diff, 1e-5);
  std::printf("converted KITTI bag vs tracking layout: T_map_sensor rotations differ by at most %.2g (Frobenius)\n",
              max_pose_diff);
}

TEST(RosBagReplayTest, SyntheticCloudsAndOdometryAtOtherStamps) {
  const testdata::TempDir dir;
  const std::string bag = SyntheticBags(dir) + "/synthetic_odometry.bag";
  auto source = OpenBag(bag);
  ASSERT_TRUE(source.ok()) << source.status().ToString();
  // Clouds at 100.5 and 100.6 s are 0.07 and 0.17 s after the last odometry (100.43 s).
  ASSERT_EQ((*source)->size(), 5u);
  EXPECT_NE((*source)->Describe().find("2 clouds left out: 2 without odometry within 0.050 s"), std::string::npos)
      << (*source)->Describe();
  EXPECT_EQ((*source)->pose_frame(), ReplayPoseFrame::kNone);
  auto first = (*source)->Read(0);
  ASSERT_TRUE(first.ok()) << first.status().ToString();
  // The NaN point is left out; FLOAT64 x, UINT8 intensity and UINT16 ring read.
  ASSERT_EQ(first->scan.points_sensor.size(), 3u);
  EXPECT_EQ(first->scan.ring, (std::vector<uint16_t>{0, 1, 3}));
  EXPECT_EQ(first->scan.points_sensor[2].x, 8.0f);
  EXPECT_EQ(first->scan.points_sensor[2].intensity, 30.0f);
  EXPECT_EQ(first->scan.sensor_id, "lidar");
  EXPECT_DOUBLE_EQ(first->scan.timestamp_s, 100.0);
  // 0.03 s before the first odometry: held at it (x = 0.3 m).
  EXPECT_NEAR(first->T_odom_base.translation().x(), 0.3, 1e-9);
  EXPECT_TRUE(first->T_base_sensor.translation().isApprox(Eigen::Vector3d(1, 0, 2)));
  EXPECT_FALSE(first->T_map_sensor.has_value());
  // 100.2 s lies between 100.13 and 100.23 s: interpolated, x = 10 (t - 100).
  auto third = (*source)->Read(2);
  ASSERT_TRUE(third.ok());
  EXPECT_NEAR(third->T_odom_base.translation().x(), 2.0, 1e-6);
  EXPECT_EQ(third->scan.points_sensor[0].x, static_cast<float>(5.02));

  RosBagInputs wide;
  wide.sync_tolerance_s = 0.2;
  auto all = OpenBag(bag, ReplayPoses::kAuto, wide);
  ASSERT_TRUE(all.ok());
  EXPECT_EQ((*all)->size(), 7u);

  auto provided = OpenBag(bag, ReplayPoses::kProvided);
  ASSERT_TRUE(provided.ok()) << provided.status().ToString();
  EXPECT_EQ((*provided)->pose_frame(), ReplayPoseFrame::kSourceFrame);
  auto posed = (*provided)->Read(2);
  ASSERT_TRUE(posed.ok() && posed->T_map_sensor.has_value());
  EXPECT_TRUE(posed->T_map_sensor->translation().isApprox(Eigen::Vector3d(3, 0, 2), 1e-6));
}

TEST(RosBagReplayTest, ErrorsNameTheTopicOrFlag) {
  const testdata::TempDir dir;
  const std::string bags = SyntheticBags(dir);
  auto two = OpenBag(bags + "/synthetic_two_clouds.bag");
  ASSERT_FALSE(two.ok());
  EXPECT_EQ(two.status().code(), StatusCode::kInvalidArgument);
  EXPECT_NE(two.status().message().find("2 sensor_msgs/PointCloud2 topics (/front, /rear): choose one with --cloud-topic"),
            std::string::npos)
      << two.status().message();
  RosBagInputs rear;
  rear.cloud_topic = "/rear";
  auto chosen = OpenBag(bags + "/synthetic_two_clouds.bag", ReplayPoses::kAuto, rear);
  ASSERT_TRUE(chosen.ok()) << chosen.status().ToString();
  EXPECT_EQ((*chosen)->Read(0)->scan.sensor_id, "rear");

  auto no_poses = OpenBag(bags + "/synthetic_two_clouds.bag", ReplayPoses::kProvided, rear);
  ASSERT_FALSE(no_poses.ok());
  EXPECT_EQ(no_poses.status().code(), StatusCode::kInvalidArgument);
  EXPECT_NE(no_poses.status().message().find("--poses provided"), std::string::npos);

  RosBagInputs missing;
  missing.cloud_topic = "/velodyne_points";
  auto absent = OpenBag(bags + "/synthetic_odometry.bag", ReplayPoses::kAuto, missing);
  ASSERT_FALSE(absent.ok());
  EXPECT_EQ(absent.status().code(), StatusCode::kNotFound);
  EXPECT_NE(absent.status().message().find("--cloud-topic /velodyne_points: no such topic"), std::string::npos)
      << absent.status().message();
  RosBagInputs wrong_type;
  wrong_type.cloud_topic = "/odom";
  auto wrong = OpenBag(bags + "/synthetic_odometry.bag", ReplayPoses::kAuto, wrong_type);
  ASSERT_FALSE(wrong.ok());
  EXPECT_NE(wrong.status().message().find("is a nav_msgs/Odometry topic, expected a sensor_msgs/PointCloud2"),
            std::string::npos)
      << wrong.status().message();
  RosBagInputs base;
  base.base_frame = "chassis";
  auto no_chain = OpenBag(bags + "/synthetic_odometry.bag", ReplayPoses::kAuto, base);
  ASSERT_FALSE(no_chain.ok());
  EXPECT_NE(no_chain.status().message().find("'chassis'"), std::string::npos) << no_chain.status().message();

  std::ofstream(dir.File("not_a_bag.bag")) << "#ROSBAG V1.2\n";
  auto not_bag = OpenBag(dir.File("not_a_bag.bag"));
  ASSERT_FALSE(not_bag.ok());
  EXPECT_EQ(not_bag.status().code(), StatusCode::kNotFound);
  EXPECT_NE(not_bag.status().message().find("not a ROS 1 bag"), std::string::npos) << not_bag.status().message();
}

readers::rosbag_io::BagCloud XyzCloud(uint32_t points) {
  readers::rosbag_io::BagCloud cloud;
  cloud.height = 1;
  cloud.width = points;
  cloud.point_step = 12;
  cloud.row_step = 12 * points;
  cloud.fields = {{"x", 0, 7, 1}, {"y", 4, 7, 1}, {"z", 8, 7, 1}};
  cloud.data.assign(cloud.row_step, 0);
  return cloud;
}

TEST(RosBagReplayTest, CloudsThatDoNotDecodeSayWhy) {
  readers::rosbag_io::BagCloud short_data = XyzCloud(4);
  short_data.data.resize(40);
  auto lost = readers::ScanFromCloud(short_data, "/points message 3");
  ASSERT_FALSE(lost.ok());
  EXPECT_EQ(lost.status().code(), StatusCode::kDataLoss);
  EXPECT_NE(lost.status().message().find("/points message 3: 40 data bytes"), std::string::npos);

  readers::rosbag_io::BagCloud no_z = XyzCloud(2);
  no_z.fields.pop_back();
  auto missing = readers::ScanFromCloud(no_z, "m");
  ASSERT_FALSE(missing.ok());
  EXPECT_NE(missing.status().message().find("FLOAT32 or FLOAT64 field z"), std::string::npos);

  readers::rosbag_io::BagCloud big = XyzCloud(2);
  big.is_bigendian = true;
  EXPECT_EQ(readers::ScanFromCloud(big, "m").status().code(), StatusCode::kInvalidArgument);

  readers::rosbag_io::BagCloud beyond = XyzCloud(2);
  beyond.fields[2].offset = 10;
  auto out = readers::ScanFromCloud(beyond, "m");
  ASSERT_FALSE(out.ok());
  EXPECT_NE(out.status().message().find("field z ends beyond point_step 12"), std::string::npos);

  auto fine = readers::ScanFromCloud(XyzCloud(2), "m");
  ASSERT_TRUE(fine.ok());
  EXPECT_EQ(fine->points_sensor.size(), 2u);
  EXPECT_FALSE(fine->has_ring());
}

}  // namespace
}  // namespace mapserver::client
