// ROS 1 and ROS 2 bags as replay sources (issue 21):
// - a bag CONVERTED from the real kitti-tracking-0000 frames by client/kitti_to_rosbag.py reads
//   as the same frames as the tracking layout (points and stamps exactly; poses to the precision
//   a TF quaternion holds of the rounded KITTI calibration), with /tf or nav_msgs/Odometry;
// - SYNTHETIC bags (tests/client/make_synthetic_bags.py) for what the KITTI bag lacks: FLOAT64
//   coordinates, NaN returns, rings, odometry at other stamps (interpolated, held, left out),
//   and the errors that name the flag to set;
// - ROS 2 bags (sqlite3 storage, CDR) written by client/ros2bag_writer.py with the same messages
//   read as exactly the same frames as those ROS 1 bags; the CDR reader's alignment and errors.
#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <span>
#include <string>
#include <utility>
#include <vector>

#include "client/replay_source.h"
#include "readers/rosbag/cdr.h"
#include "readers/rosbag/ros2_bag.h"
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

// `format` ros1: a .bag file; ros2, ros2-mcap: a bag folder, named kitti_<odometry>_<format>.
std::string KittiBag(const testdata::TempDir& dir, const std::string& odometry, const std::string& format = "ros1",
                     const std::string& compression = "lz4") {
  const std::string bag = dir.File("kitti_" + odometry + (format == "ros1" ? ".bag" : "_" + format));
  Run(std::string(MAPSERVER_ROSBAG_PYTHON) + " " + MAPSERVER_KITTI_TO_ROSBAG + " " +
      testdata::DataPath("kitti-tracking-0000") + " " + bag + " --count " + std::to_string(kFrames) +
      " --odometry " + odometry + " --format " + format + " --compression " + compression);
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
  EXPECT_EQ((*bag)->Describe().rfind("ROS 1 bag kitti_tf.bag (5 scans of /kitti/velo/pointcloud, frame velo_link), "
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

std::string FileBytes(const std::string& path) {
  std::ifstream in(path, std::ios::binary | std::ios::ate);
  std::string bytes(static_cast<size_t>(std::max<std::streamoff>(0, in.tellg())), '\0');
  in.seekg(0);
  in.read(bytes.data(), static_cast<std::streamsize>(bytes.size()));
  return bytes;
}

// Every frame of `a` equals `b`'s: points, rings, stamps, poses and fixes bit for bit.
void ExpectSameFrames(const ReplaySource& a, const ReplaySource& b) {
  ASSERT_EQ(a.size(), b.size());
  EXPECT_EQ(a.pose_frame(), b.pose_frame());
  for (size_t i = 0; i < a.size(); ++i) {
    auto x = a.Read(i);
    auto y = b.Read(i);
    ASSERT_TRUE(x.ok()) << x.status().ToString();
    ASSERT_TRUE(y.ok()) << y.status().ToString();
    ASSERT_EQ(x->scan.points_sensor.size(), y->scan.points_sensor.size()) << i;
    for (size_t p = 0; p < x->scan.points_sensor.size(); ++p) {
      ASSERT_EQ(x->scan.points_sensor[p].x, y->scan.points_sensor[p].x) << i << " " << p;
      ASSERT_EQ(x->scan.points_sensor[p].y, y->scan.points_sensor[p].y);
      ASSERT_EQ(x->scan.points_sensor[p].z, y->scan.points_sensor[p].z);
      ASSERT_EQ(x->scan.points_sensor[p].intensity, y->scan.points_sensor[p].intensity);
    }
    EXPECT_EQ(x->scan.ring, y->scan.ring) << i;
    EXPECT_EQ(x->scan.sensor_id, y->scan.sensor_id) << i;
    EXPECT_EQ(x->scan.timestamp_s, y->scan.timestamp_s) << i;
    EXPECT_EQ(x->T_base_sensor.matrix(), y->T_base_sensor.matrix()) << i;
    EXPECT_EQ(x->T_odom_base.matrix(), y->T_odom_base.matrix()) << i;
    ASSERT_EQ(x->T_map_sensor.has_value(), y->T_map_sensor.has_value()) << i;
    if (x->T_map_sensor) {
      EXPECT_EQ(x->T_map_sensor->matrix(), y->T_map_sensor->matrix()) << i;
    }
    ASSERT_EQ(x->gnss.has_value(), y->gnss.has_value()) << i;
    if (x->gnss) {
      EXPECT_EQ(x->gnss->position.lat_deg, y->gnss->position.lat_deg);
      EXPECT_EQ(x->gnss->position.lon_deg, y->gnss->position.lon_deg);
      EXPECT_EQ(x->gnss->position.alt_m, y->gnss->position.alt_m);
      EXPECT_EQ(x->gnss->horizontal_stddev_m, y->gnss->horizontal_stddev_m);
    }
  }
}

TEST(RosBagReplayTest, ARos2BagOfTheKittiFramesReadsAsTheRos1Bag) {
  const testdata::TempDir dir;
  // sqlite3 storage with /tf and with nav_msgs/Odometry; MCAP with zstd and with lz4 chunks.
  struct Case {
    std::string odometry, format, compression, file;
  };
  const Case cases[] = {{"tf", "ros2", "none", "kitti_tf_ros2_0.db3"},
                        {"odom", "ros2", "none", "kitti_odom_ros2_0.db3"},
                        {"tf", "ros2-mcap", "zstd", "kitti_tf_ros2-mcap_0.mcap"},
                        {"odom", "ros2-mcap", "lz4", "kitti_odom_ros2-mcap_0.mcap"}};
  for (const Case& c : cases) {
    SCOPED_TRACE(c.format + " " + c.odometry + " " + c.compression);
    auto ros1 = OpenBag(dir.File("kitti_" + c.odometry + ".bag"));
    if (!ros1.ok()) ros1 = OpenBag(KittiBag(dir, c.odometry));
    const std::string folder = KittiBag(dir, c.odometry, c.format, c.compression);
    auto ros2 = OpenBag(folder);
    ASSERT_TRUE(ros1.ok()) << ros1.status().ToString();
    ASSERT_TRUE(ros2.ok()) << ros2.status().ToString();
    EXPECT_EQ((*ros2)->Describe().rfind("ROS 2 bag kitti_" + c.odometry + "_" + c.format +
                                            " (5 scans of /kitti/velo/pointcloud",
                                        0),
              0u)
        << (*ros2)->Describe();
    EXPECT_EQ((*ros2)->pose_frame(), ReplayPoseFrame::kMapEnu);
    ExpectSameFrames(**ros2, **ros1);
    // The storage file alone is the same bag.
    auto file = OpenBag(folder + "/" + c.file);
    ASSERT_TRUE(file.ok()) << file.status().ToString();
    ExpectSameFrames(**file, **ros1);
  }
}

TEST(RosBagReplayTest, SyntheticRos2BagsReadAsTheRos1Ones) {
  const testdata::TempDir dir;
  const std::string bags = SyntheticBags(dir);
  for (const double tolerance_s : {0.05, 0.2}) {
    RosBagInputs inputs;
    inputs.sync_tolerance_s = tolerance_s;
    for (const ReplayPoses poses : {ReplayPoses::kAuto, ReplayPoses::kProvided}) {
      auto ros1 = OpenBag(bags + "/synthetic_odometry.bag", poses, inputs);
      ASSERT_TRUE(ros1.ok()) << ros1.status().ToString();
      for (const char* storage : {"ros2", "mcap", "mcap_lz4", "mcap_unchunked", "zstd_message", "zstd_file"}) {
        SCOPED_TRACE(storage);
        auto ros2 = OpenBag(bags + "/synthetic_odometry_" + storage, poses, inputs);
        ASSERT_TRUE(ros2.ok()) << ros2.status().ToString();
        EXPECT_EQ((*ros2)->size(), tolerance_s < 0.1 ? 5u : 7u);
        // FLOAT64 coordinates, a NaN return left out, UINT8 intensity, UINT16 rings.
        ASSERT_EQ((*ros2)->Read(0)->scan.ring, (std::vector<uint16_t>{0, 1, 3}));
        ExpectSameFrames(**ros2, **ros1);
      }
    }
  }
  for (const char* storage : {"ros2", "mcap", "mcap_unchunked"}) {
    auto two = OpenBag(bags + "/synthetic_two_clouds_" + storage);
    ASSERT_FALSE(two.ok());
    EXPECT_NE(two.status().message().find("2 sensor_msgs/PointCloud2 topics (/front, /rear): choose one with --cloud-topic"),
              std::string::npos)
        << two.status().message();
  }
  RosBagInputs wrong_type;
  wrong_type.cloud_topic = "/odom";
  auto wrong = OpenBag(bags + "/synthetic_odometry_ros2", ReplayPoses::kAuto, wrong_type);
  ASSERT_FALSE(wrong.ok());
  EXPECT_NE(wrong.status().message().find("is a nav_msgs/Odometry topic, expected a sensor_msgs/PointCloud2"),
            std::string::npos)
      << wrong.status().message();
}

TEST(RosBagReplayTest, Ros2BagsThatCannotBeReadSayWhy) {
  const testdata::TempDir dir;
  const std::string bags = SyntheticBags(dir);
  auto truncated = OpenBag(bags + "/synthetic_truncated_ros2");
  ASSERT_FALSE(truncated.ok());
  EXPECT_EQ(truncated.status().code(), StatusCode::kDataLoss);
  EXPECT_NE(truncated.status().message().find("/points message 0: does not read as a sensor_msgs/PointCloud2: truncated"),
            std::string::npos)
      << truncated.status().message();

  // rosbag2 compression other than zstd, and a per-file zstd bag whose file is cut.
  const std::string bz2 = dir.File("bz2_bag");
  std::filesystem::create_directories(bz2);
  std::ofstream(bz2 + "/metadata.yaml") << "rosbag2_bagfile_information:\n  storage_identifier: sqlite3\n"
                                           "  compression_format: bz2\n  compression_mode: FILE\n";
  auto bz2_bag = OpenBag(bz2);
  ASSERT_FALSE(bz2_bag.ok());
  EXPECT_EQ(bz2_bag.status().code(), StatusCode::kUnimplemented);
  EXPECT_NE(bz2_bag.status().message().find("compression_format 'bz2' is not read (zstd is)"), std::string::npos)
      << bz2_bag.status().message();
  const std::string cut_zstd = dir.File("cut_zstd");
  std::filesystem::create_directories(cut_zstd);
  std::filesystem::copy_file(bags + "/synthetic_odometry_zstd_file/metadata.yaml", cut_zstd + "/metadata.yaml");
  const std::string packed = FileBytes(bags + "/synthetic_odometry_zstd_file/synthetic_odometry_zstd_file_0.db3.zstd");
  std::ofstream(cut_zstd + "/cut_zstd_0.db3.zstd", std::ios::binary) << packed.substr(0, packed.size() / 2);
  auto cut_file = OpenBag(cut_zstd);
  ASSERT_FALSE(cut_file.ok());
  EXPECT_EQ(cut_file.status().code(), StatusCode::kDataLoss);
  EXPECT_NE(cut_file.status().message().find("zstd: the file ends early"), std::string::npos)
      << cut_file.status().message();

  const std::string other = dir.File("other_storage");
  std::filesystem::create_directories(other);
  std::ofstream(other + "/metadata.yaml") << "rosbag2_bagfile_information:\n  version: 8\n  storage_identifier: foo\n";
  auto unsupported = OpenBag(other);
  ASSERT_FALSE(unsupported.ok());
  EXPECT_EQ(unsupported.status().code(), StatusCode::kUnimplemented);
  EXPECT_NE(unsupported.status().message().find("storage 'foo' is not read (sqlite3 and mcap are)"), std::string::npos)
      << unsupported.status().message();

  // An MCAP file cut after its magic, one cut inside its chunk, one whose chunk fails its CRC.
  const std::string mcap = dir.File("mcap_bag");
  std::filesystem::create_directories(mcap);
  std::ofstream(mcap + "/mcap_bag_0.mcap", std::ios::binary) << "\x89MCAP0\r\n";
  auto empty = OpenBag(mcap);
  ASSERT_FALSE(empty.ok());
  EXPECT_EQ(empty.status().code(), StatusCode::kDataLoss);
  EXPECT_NE(empty.status().message().find("ends at byte 8 before its Data End"), std::string::npos)
      << empty.status().message();
  const std::string good = bags + "/synthetic_odometry_mcap/synthetic_odometry_mcap_0.mcap";
  const std::string bytes = FileBytes(good);
  ASSERT_GT(bytes.size(), 200u);
  std::ofstream(dir.File("cut.mcap"), std::ios::binary) << bytes.substr(0, bytes.size() / 2);
  auto cut = OpenBag(dir.File("cut.mcap"));
  ASSERT_FALSE(cut.ok());
  EXPECT_EQ(cut.status().code(), StatusCode::kDataLoss);
  EXPECT_NE(cut.status().message().find("runs past the end"), std::string::npos) << cut.status().message();
  // A chunk whose uncompressed size says 1 TiB: refused, not allocated. The first chunk follows the
  // magic (8 bytes) and the Header record (9 + "ros2" + "mapserver ros2bag_writer" = 45 bytes);
  // its uncompressed_size is at byte 16 of its content.
  std::string huge = FileBytes(bags + "/synthetic_two_clouds_mcap/synthetic_two_clouds_mcap_0.mcap");
  ASSERT_EQ(huge[53], '\x06');  // a Chunk
  for (int i = 0; i < 8; ++i) huge[static_cast<size_t>(78 + i)] = i == 5 ? '\x01' : '\0';  // 2^40
  std::ofstream(dir.File("huge.mcap"), std::ios::binary) << huge;
  auto too_big = OpenBag(dir.File("huge.mcap"), ReplayPoses::kAuto, RosBagInputs{"/front", "", "", "", "", 0.05});
  ASSERT_FALSE(too_big.ok());
  EXPECT_EQ(too_big.status().code(), StatusCode::kDataLoss);
  EXPECT_NE(too_big.status().message().find("1099511627776 bytes uncompressed, more than"), std::string::npos)
      << too_big.status().message();
  // The uncompressed chunk of the two-cloud bag: a flipped byte near its end (a point's data).
  const std::string plain = bags + "/synthetic_two_clouds_mcap/synthetic_two_clouds_mcap_0.mcap";
  std::string flipped = FileBytes(plain);
  ASSERT_GT(flipped.size(), 100u);
  flipped[flipped.size() - 60] = static_cast<char>(flipped[flipped.size() - 60] ^ 0x40);
  std::ofstream(dir.File("flipped.mcap"), std::ios::binary) << flipped;
  RosBagInputs front;
  front.cloud_topic = "/front";
  auto corrupt = OpenBag(dir.File("flipped.mcap"), ReplayPoses::kAuto, front);
  ASSERT_FALSE(corrupt.ok());
  EXPECT_EQ(corrupt.status().code(), StatusCode::kDataLoss);
  EXPECT_NE(corrupt.status().message().find("fails its CRC"), std::string::npos) << corrupt.status().message();

  const std::string not_sqlite = dir.File("not_sqlite");
  std::filesystem::create_directories(not_sqlite);
  std::ofstream(not_sqlite + "/not_sqlite_0.db3") << "not a database, but long enough to be looked at";
  auto not_db = OpenBag(not_sqlite);
  ASSERT_FALSE(not_db.ok());
  EXPECT_EQ(not_db.status().code(), StatusCode::kNotFound);
  EXPECT_NE(not_db.status().message().find("not an SQLite database"), std::string::npos) << not_db.status().message();

  EXPECT_TRUE(readers::LooksLikeRos2Bag(bags + "/synthetic_odometry_ros2"));
  EXPECT_TRUE(readers::LooksLikeRos2Bag(bags + "/synthetic_odometry_ros2/synthetic_odometry_ros2_0.db3"));
  EXPECT_FALSE(readers::LooksLikeRos2Bag(bags + "/synthetic_odometry.bag"));
  EXPECT_FALSE(readers::LooksLikeRos2Bag(testdata::DataPath("kitti-tracking-0000")));
  const std::string other_yaml = dir.File("other_yaml");
  std::filesystem::create_directories(other_yaml);
  std::ofstream(other_yaml + "/metadata.yaml") << "dataset: not a bag\n";
  EXPECT_FALSE(readers::LooksLikeRos2Bag(other_yaml));
  EXPECT_TRUE(readers::LooksLikeRos2Bag(mcap));
  EXPECT_TRUE(readers::LooksLikeRos2Bag(good));
  EXPECT_FALSE(readers::LooksLikeRos2Bag(dir.File("other_yaml/metadata.yaml")));
}

TEST(RosBagReplayTest, EveryCutOfACloudMessageIsRefused) {
  const testdata::TempDir dir;
  const std::string cdr = FileBytes(SyntheticBags(dir) + "/synthetic_cloud.cdr");
  const std::vector<uint8_t> message(cdr.begin(), cdr.end());
  ASSERT_GT(message.size(), 100u);
  auto whole = readers::DecodeCloudCdr(message);
  ASSERT_TRUE(whole.ok()) << whole.status().ToString();
  EXPECT_EQ(whole->frame, "lidar");
  EXPECT_EQ(whole->width, 4u);
  EXPECT_EQ(whole->point_step, 28u);
  ASSERT_EQ(whole->fields.size(), 5u);
  EXPECT_EQ(whole->fields[4].name, "ring");
  EXPECT_EQ(whole->fields[4].datatype, 4);  // UINT16
  EXPECT_EQ(whole->data.size(), 112u);
  auto scan = readers::ScanFromCloud(*whole, "synthetic");
  ASSERT_TRUE(scan.ok()) << scan.status().ToString();
  EXPECT_EQ(scan->points_sensor.size(), 3u);
  for (size_t length = 0; length < message.size(); ++length) {
    auto cut = readers::DecodeCloudCdr(std::span<const uint8_t>(message.data(), length));
    ASSERT_FALSE(cut.ok()) << length;
    EXPECT_TRUE(cut.status().code() == StatusCode::kDataLoss || cut.status().code() == StatusCode::kInvalidArgument)
        << length << ": " << cut.status().ToString();
  }
}

// Found by tests/fuzz/ros2_bag_fuzzer (a 15 s timeout): no columns, no data, row_step 0 and
// 4 billion rows matched the size check, and every row was visited. Now no points, at once.
TEST(RosBagReplayTest, FuzzACloudOfRowsWithoutColumnsHasNoPoints) {
  readers::rosbag_io::BagCloud rows_only = XyzCloud(0);
  rows_only.height = 4000000000u;
  rows_only.row_step = 0;
  auto empty = readers::ScanFromCloud(rows_only, "m");
  ASSERT_TRUE(empty.ok()) << empty.status().ToString();
  EXPECT_EQ(empty->points_sensor.size(), 0u);
}

// Found by tests/fuzz/ros2_bag_fuzzer ("finite points"): a FLOAT64 coordinate of 1e300 is finite
// as a double but infinite as the float a Scan holds. Such a point is left out like a NaN return.
TEST(RosBagReplayTest, FuzzAFloat64PointBeyondFloatRangeIsLeftOut) {
  readers::rosbag_io::BagCloud cloud;
  cloud.height = 1;
  cloud.width = 2;
  cloud.point_step = 24;
  cloud.row_step = 48;
  cloud.fields = {{"x", 0, 8, 1}, {"y", 8, 8, 1}, {"z", 16, 8, 1}};
  const std::array<double, 6> xyz = {1e300, 2.0, 3.0, 4.0, 5.0, 6.0};
  cloud.data.resize(48);
  std::memcpy(cloud.data.data(), xyz.data(), 48);
  auto scan = readers::ScanFromCloud(cloud, "m");
  ASSERT_TRUE(scan.ok()) << scan.status().ToString();
  ASSERT_EQ(scan->points_sensor.size(), 1u);
  EXPECT_EQ(scan->points_sensor[0].x, 4.0f);
  EXPECT_EQ(scan->points_sensor[0].z, 6.0f);
}

// The CDR bytes of a message: the encapsulation header, then `body`.
std::vector<uint8_t> Cdr(uint8_t representation, const std::vector<uint8_t>& body) {
  std::vector<uint8_t> out;
  out.reserve(4 + body.size());
  for (const uint8_t b : {uint8_t{0}, representation, uint8_t{0}, uint8_t{0}}) out.push_back(b);
  for (const uint8_t b : body) out.push_back(b);
  return out;
}

TEST(CdrReaderTest, AlignsEachPrimitiveFromAfterTheHeader) {
  // uint8 7, then a double 1.0: at byte 8 in XCDR1, at byte 4 in XCDR2.
  const std::vector<uint8_t> xcdr1 = {7, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0xf0, 0x3f};
  const std::vector<uint8_t> xcdr2 = {7, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0xf0, 0x3f};
  for (const auto& [representation, body] : {std::pair{uint8_t{1}, xcdr1}, std::pair{uint8_t{7}, xcdr2}}) {
    const std::vector<uint8_t> bytes = Cdr(representation, body);
    auto r = readers::CdrReader::Open(bytes);
    ASSERT_TRUE(r.ok()) << r.status().ToString();
    EXPECT_EQ(r->U8("a"), 7);
    EXPECT_EQ(r->F64("b"), 1.0);
    EXPECT_TRUE(r->ok()) << r->error();
  }
  // A string (length with its NUL), a uint16 after it aligned to 2, a sequence count.
  const std::vector<uint8_t> bytes = Cdr(1, {3, 0, 0, 0, 'a', 'b', 0, 0, 0x34, 0x12, 0, 0, 2, 0, 0, 0, 9, 8});
  auto r = readers::CdrReader::Open(bytes);
  ASSERT_TRUE(r.ok());
  EXPECT_EQ(r->String("s"), "ab");
  EXPECT_EQ(r->U16("u"), 0x1234);
  EXPECT_EQ(r->SequenceCount("q", 1), 2u);
  const std::span<const uint8_t> payload = r->Bytes(2, "q");
  ASSERT_EQ(payload.size(), 2u);
  EXPECT_EQ(payload[0], 9);
  EXPECT_TRUE(r->ok());
}

// A std_msgs/Header then a geometry_msgs/Vector3 as ROS 2's middlewares lay them out (the
// layout of published CDR test vectors, written out here): stamp 708 s 256 ns, frame "foo42"
// (length 6 with its NUL), 6 bytes of padding to the first double at byte 24 of the body.
TEST(CdrReaderTest, ReadsAHeaderAndDoublesAsRos2LaysThemOut) {
  std::vector<uint8_t> body = {0xc4, 0x02, 0, 0, 0x00, 0x01, 0, 0, 6, 0, 0, 0, 'f', 'o', 'o', '4', '2', 0,
                               0, 0, 0, 0, 0, 0};
  for (int i = 0; i < 3; ++i) {
    for (const uint8_t b : {0, 0, 0, 0, 0, 0, 0x60, 0x40}) body.push_back(b);  // 128.0
  }
  const std::vector<uint8_t> bytes = Cdr(1, body);
  auto r = readers::CdrReader::Open(bytes);
  ASSERT_TRUE(r.ok());
  EXPECT_EQ(r->I32("sec"), 708);
  EXPECT_EQ(r->U32("nanosec"), 256u);
  EXPECT_EQ(r->String("frame_id"), "foo42");
  for (int i = 0; i < 3; ++i) EXPECT_EQ(r->F64("xyz"), 128.0);
  EXPECT_TRUE(r->ok()) << r->error();
}

TEST(CdrReaderTest, TruncatedAndForeignMessagesAreRefused) {
  const std::vector<uint8_t> short_body = Cdr(1, {1, 0, 0, 0, 0, 0, 0, 0, 0, 0});
  auto r = readers::CdrReader::Open(short_body);
  ASSERT_TRUE(r.ok());
  r->U32("height");
  EXPECT_EQ(r->F64("latitude"), 0.0);
  EXPECT_FALSE(r->ok());
  EXPECT_NE(r->error().find("truncated: latitude (8 bytes at byte 12 of 14)"), std::string::npos) << r->error();
  EXPECT_EQ(r->U32("later"), 0u);  // the first failure is kept
  EXPECT_NE(r->error().find("latitude"), std::string::npos);

  const std::vector<uint8_t> huge = Cdr(1, {0xff, 0xff, 0xff, 0x0f, 1, 2, 3});
  auto h = readers::CdrReader::Open(huge);
  ASSERT_TRUE(h.ok());
  EXPECT_EQ(h->SequenceCount("fields", 13), 0u);
  EXPECT_NE(h->error().find("fields of 268435455 elements in 3 bytes left"), std::string::npos) << h->error();

  const std::vector<uint8_t> big_endian = Cdr(0, {0, 0, 0, 1});
  EXPECT_EQ(readers::CdrReader::Open(big_endian).status().code(), StatusCode::kInvalidArgument);
  EXPECT_NE(readers::CdrReader::Open(big_endian).status().message().find("big-endian"), std::string::npos);
  const std::vector<uint8_t> tiny = {0, 1};
  EXPECT_EQ(readers::CdrReader::Open(tiny).status().code(), StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace mapserver::client
