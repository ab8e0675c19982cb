// The real `mapctl` binary against the in-process fake server: replay of the real KITTI data
// (frames byte-equal to the readers', OXTS poses in the map's ENU frame), resume, rejections,
// queries, and command-line errors.

#include <GeographicLib/LocalCartesian.hpp>
#include <gtest/gtest.h>
#include <nlohmann/json.hpp>

#include <chrono>
#include <cstring>
#include <memory>
#include <string>
#include <vector>

#include "common/packed_cells.h"
#include "common/point_codec.h"
#include "readers/kitti_odometry.h"
#include "readers/kitti_oxts.h"
#include "readers/kitti_tracking.h"
#include "readers/kitti_velodyne.h"
#include "readers/pcd.h"
#include "tests/client/fake_map_server.h"
#include "tests/integration/server_process.h"
#include "tests/testdata/testdata.h"

namespace mapserver {
namespace {

using clienttest::FakeMapServer;
using clienttest::FakeServerOptions;
using integration::BinPath;
using integration::RunProcess;
using integration::RunResult;

constexpr std::chrono::milliseconds kReplayTimeout{240000};

std::unique_ptr<FakeMapServer> StartFake(const FakeServerOptions& options = {}) {
  auto fake = FakeMapServer::Start(options);
  EXPECT_TRUE(fake.ok()) << fake.status().ToString();
  return fake.ok() ? std::move(*fake) : nullptr;
}

RunResult Mapctl(const std::vector<std::string>& args, const testdata::TempDir& temp,
                 std::chrono::milliseconds timeout = integration::kExitTimeout) {
  auto result = RunProcess(BinPath("mapctl"), args, temp.path(), timeout);
  EXPECT_TRUE(result.ok()) << result.status().ToString();
  return result.ok() ? *result : RunResult{};
}

// ScanFrame.points of `scan` as mapctl replay sends them by default (the encoding is
// deterministic, so equal bytes mean the same points).
std::string PointBytes(const Scan& scan) {
  StatusOr<EncodedPoints> encoded = EncodePoints(scan.points_sensor, *PointEncodingOfName(kDefaultPointEncodingName));
  EXPECT_TRUE(encoded.ok()) << encoded.status().ToString();
  return encoded.ok() ? encoded->bytes : std::string();
}

// The same as float32 records (--point-encoding float32: today's 16 bytes per point).
std::string Float32PointBytes(const Scan& scan) {
  std::string bytes(scan.points_sensor.size() * 16, '\0');
  std::memcpy(bytes.data(), scan.points_sensor.data(), bytes.size());
  return bytes;
}

Eigen::Quaterniond QuaternionOf(const v1::Transform& transform) {
  return {transform.rotation().w(), transform.rotation().x(), transform.rotation().y(),
          transform.rotation().z()};
}

// The wire carries a quaternion: the pose matches when the translation does and the quaternion
// equals (up to sign) the one of the reader's rotation.
void ExpectPoseEqual(const v1::Transform& sent, const Transform3d& expected, double tolerance,
                     const std::string& what) {
  EXPECT_NEAR(sent.translation_m().x(), expected.translation().x(), tolerance) << what;
  EXPECT_NEAR(sent.translation_m().y(), expected.translation().y(), tolerance) << what;
  EXPECT_NEAR(sent.translation_m().z(), expected.translation().z(), tolerance) << what;
  const Eigen::Quaterniond q_sent = QuaternionOf(sent);
  Eigen::Quaterniond q_expected(expected.linear());
  if (q_expected.dot(q_sent) < 0) q_expected.coeffs() *= -1.0;
  EXPECT_NEAR((q_sent.coeffs() - q_expected.coeffs()).norm(), 0.0, tolerance) << what;
}

std::vector<uint64_t> StoredSeqs(const FakeMapServer& fake) {
  std::vector<uint64_t> seqs;
  for (const v1::ScanFrame& frame : fake.stored_frames()) seqs.push_back(frame.seq());
  return seqs;
}

std::vector<uint64_t> Range(uint64_t first, uint64_t last) {
  std::vector<uint64_t> seqs;
  for (uint64_t s = first; s <= last; ++s) seqs.push_back(s);
  return seqs;
}

// T_map_sensor of a tracking frame in the ENU frame at `origin`, computed here straight from
// GeographicLib (not through client/map_frame.h): position from LocalCartesian::Forward, the
// OXTS orientation Rz(yaw) Ry(pitch) Rx(roll) in the fix's own ENU frame turned into the
// origin's by Forward's matrix, then the calibration.
Transform3d ExpectedEnuVeloPose(const readers::OxtsRecord& origin, const readers::OxtsRecord& r,
                                const Transform3d& T_imu_velo) {
  const GeographicLib::LocalCartesian local(origin.lat_deg, origin.lon_deg, origin.alt_m);
  Eigen::Vector3d p;
  std::vector<double> m(9);
  local.Forward(r.lat_deg, r.lon_deg, r.alt_m, p.x(), p.y(), p.z(), m);
  const Eigen::Matrix3d M = Eigen::Map<const Eigen::Matrix<double, 3, 3, Eigen::RowMajor>>(m.data());
  Transform3d T_map_imu = Transform3d::Identity();
  T_map_imu.linear() = M * (Eigen::AngleAxisd(r.yaw_rad, Eigen::Vector3d::UnitZ()) *
                            Eigen::AngleAxisd(r.pitch_rad, Eigen::Vector3d::UnitY()) *
                            Eigen::AngleAxisd(r.roll_rad, Eigen::Vector3d::UnitX()))
                               .toRotationMatrix();
  T_map_imu.translation() = p;
  return T_map_imu * T_imu_velo;
}

v1::GeodeticPoint PointOf(const readers::OxtsRecord& r) {
  v1::GeodeticPoint point;
  point.set_lat_deg(r.lat_deg);
  point.set_lon_deg(r.lon_deg);
  point.set_alt_m(r.alt_m);
  return point;
}

// The fake map has no origin: the poses go in the ENU frame at the first sent frame's fix
// (the one the server adopts), and mapctl says so.
// --estimate-on-client: every frame goes out with its probabilities (2 bytes per point, a valid
// pair each) and says which estimator made them on the robot.
TEST(MapctlReplayTest, EstimateOnClientSendsEveryFramesProbabilities) {
  const std::string root = testdata::DataPath("kitti-tracking-0000");
  auto fake = StartFake();
  ASSERT_NE(fake, nullptr);
  testdata::TempDir temp;
  const RunResult result = Mapctl({"replay", root, "--robot", "car", "--map", "m", "--poses", "provided", "--count",
                                   "3", "--estimate-on-client", "--client-estimator", "diffseq", "--server",
                                   fake->target()},
                                  temp, kReplayTimeout);
  ASSERT_TRUE(result.exit.ExitedWith(0)) << result.exit.ToString() << result.stderr_text;
  const auto frames = fake->stored_frames();
  ASSERT_EQ(frames.size(), 3u);
  for (const v1::ScanFrame& sent : frames) {
    EXPECT_EQ(sent.probabilities().size(), 2u * sent.point_count()) << sent.seq();
    EXPECT_EQ(sent.probabilities_source(), "diffseq on the robot") << sent.seq();
    for (size_t i = 0; i + 1 < sent.probabilities().size(); i += 2) {
      ASSERT_LE(static_cast<unsigned char>(sent.probabilities()[i]) +
                    static_cast<unsigned char>(sent.probabilities()[i + 1]),
                255)
          << "frame " << sent.seq() << " point " << i / 2;
    }
  }
  const RunResult unknown = Mapctl({"replay", root, "--robot", "car", "--map", "m", "--count", "1",
                                    "--estimate-on-client", "--client-estimator", "nope", "--server", fake->target()},
                                   temp, kReplayTimeout);
  EXPECT_FALSE(unknown.exit.ExitedWith(0));
  EXPECT_NE(unknown.stderr_text.find("nope"), std::string::npos) << unknown.stderr_text;
}

// --range-image-*: the robot's sensor for --estimate-on-client (the server's
// dynamics.range_image); 16 rows take the 16-row CNN, a field of view upside down is refused.
TEST(MapctlReplayTest, EstimateOnClientTakesTheSensorsRangeImage) {
  const std::string root = testdata::DataPath("kitti-tracking-0000");
  auto fake = StartFake();
  ASSERT_NE(fake, nullptr);
  testdata::TempDir temp;
  const RunResult result = Mapctl({"replay", root, "--robot", "car", "--map", "m", "--poses", "provided", "--count",
                                   "2", "--estimate-on-client", "--range-image-rows", "16", "--server", fake->target()},
                                  temp, kReplayTimeout);
  ASSERT_TRUE(result.exit.ExitedWith(0)) << result.exit.ToString() << result.stderr_text;
  const auto frames = fake->stored_frames();
  ASSERT_EQ(frames.size(), 2u);
  for (const v1::ScanFrame& sent : frames) {
    EXPECT_EQ(sent.probabilities().size(), 2u * sent.point_count()) << sent.seq();
    EXPECT_EQ(sent.probabilities_source(), "cnn on the robot") << sent.seq();
  }
  const RunResult upside_down =
      Mapctl({"replay", root, "--robot", "car", "--map", "m", "--count", "1", "--estimate-on-client",
              "--range-image-fov-up", "-30", "--range-image-fov-down", "10", "--server", fake->target()},
             temp, kReplayTimeout);
  EXPECT_FALSE(upside_down.exit.ExitedWith(0));
  EXPECT_NE(upside_down.stderr_text.find("fov_up_deg"), std::string::npos) << upside_down.stderr_text;
}

TEST(MapctlReplayTest, KittiTrackingSendsExactlyTheReaderFramesAndOxtsPoses) {
  const std::string root = testdata::DataPath("kitti-tracking-0000");
  auto sequence = readers::OpenKittiTrackingSequence(root);
  ASSERT_TRUE(sequence.ok()) << sequence.status().ToString();
  auto fake = StartFake();
  ASSERT_NE(fake, nullptr);
  testdata::TempDir temp;
  const RunResult result = Mapctl({"replay", root, "--robot", "car", "--map", "m", "--poses",
                                   "provided", "--server", fake->target()},
                                  temp, kReplayTimeout);
  ASSERT_TRUE(result.exit.ExitedWith(0)) << result.exit.ToString() << result.stderr_text;
  EXPECT_NE(result.stderr_text.find("frames acked"), std::string::npos) << result.stderr_text;
  EXPECT_NE(result.stdout_text.find("map frame: the map has no origin yet: poses in the ENU frame "
                                    "at the first sent frame's GNSS fix (49.0110849, 8.4230495"),
            std::string::npos)
      << result.stdout_text;
  EXPECT_NE(result.stderr_text.find("converted into the map's ENU frame"), std::string::npos)
      << result.stderr_text;

  const auto frames = fake->stored_frames();
  ASSERT_EQ(frames.size(), sequence->scan_frames.size());
  EXPECT_EQ(fake->duplicates_received(), 0u);
  const auto imu_poses = readers::OxtsToPoses(sequence->oxts).T_imu0_imu;
  const Transform3d T_imu_velo = sequence->calib.T_velo_imu->inverse();
  const readers::OxtsRecord& first = sequence->oxts[static_cast<size_t>(sequence->scan_frames[0])];
  for (size_t i = 0; i < frames.size(); ++i) {
    const int frame_number = sequence->scan_frames[i];
    const auto pose_index = static_cast<size_t>(frame_number);
    auto scan = sequence->ReadScan(frame_number);
    ASSERT_TRUE(scan.ok()) << scan.status().ToString();
    const v1::ScanFrame& sent = frames[i];
    const std::string what = "frame " + std::to_string(frame_number);
    EXPECT_EQ(sent.seq(), i + 1) << what;
    EXPECT_EQ(sent.point_count(), scan->size()) << what;
    EXPECT_TRUE(sent.points() == PointBytes(*scan)) << what << ": points differ";
    EXPECT_EQ(sent.point_encoding(), v1::POINT_ENCODING_INT16_DELTA) << what;
    EXPECT_EQ(sent.timestamp_s(), scan->timestamp_s) << what;
    ASSERT_TRUE(sent.has_t_map_sensor()) << what;
    const readers::OxtsRecord& oxts = sequence->oxts[pose_index];
    ExpectPoseEqual(sent.t_map_sensor(), ExpectedEnuVeloPose(first, oxts, T_imu_velo), 1e-9, what);
    // Odometry stays in the devkit's frame of the first OXTS record (odom is arbitrary).
    ExpectPoseEqual(sent.t_odom_base(), imu_poses[pose_index], 1e-9, what);
    ExpectPoseEqual(sent.t_base_sensor(), T_imu_velo, 1e-12, what);
    ASSERT_TRUE(sent.has_gnss()) << what;
    EXPECT_EQ(sent.gnss().lat_deg(), oxts.lat_deg) << what;
    EXPECT_EQ(sent.gnss().lon_deg(), oxts.lon_deg) << what;
    EXPECT_EQ(sent.gnss().alt_m(), oxts.alt_m) << what;
    EXPECT_EQ(sent.gnss().horizontal_stddev_m(), oxts.pos_accuracy_m) << what;
  }
  // The unconverted poses (the devkit frame of OXTS record 0) are far off these: the frame
  // matters. Frame 153 lies ~45 m from frame 54 in both frames, but in different directions.
  const Transform3d& old_last = sequence->T_world_velo[static_cast<size_t>(sequence->scan_frames.back())];
  const v1::Vector3& sent_last = frames.back().t_map_sensor().translation_m();
  EXPECT_GT((old_last.translation() - Eigen::Vector3d(sent_last.x(), sent_last.y(), sent_last.z())).norm(),
            10.0);
}

// A map with an origin (the fix of frame 100, not the first sent frame's): the poses go in ENU
// there, and frame 100's sensor pose is the calibration turned by its heading, at the origin.
TEST(MapctlReplayTest, TrackingPosesGoInTheMapsEnuFrameAtItsOrigin) {
  const std::string root = testdata::DataPath("kitti-tracking-0000");
  auto sequence = readers::OpenKittiTrackingSequence(root);
  ASSERT_TRUE(sequence.ok()) << sequence.status().ToString();
  const readers::OxtsRecord& origin = sequence->oxts[100];
  FakeServerOptions options;
  options.map_origin = PointOf(origin);
  auto fake = StartFake(options);
  ASSERT_NE(fake, nullptr);
  testdata::TempDir temp;
  // Frames 40..49 of the folder are drive frames 94..103.
  const RunResult result = Mapctl({"replay", root, "--robot", "car", "--map", "m", "--first",
                                   "40", "--count", "10", "--quiet", "--server", fake->target()},
                                  temp, kReplayTimeout);
  ASSERT_TRUE(result.exit.ExitedWith(0)) << result.exit.ToString() << result.stderr_text;
  EXPECT_NE(result.stdout_text.find("map frame: poses in the map's ENU frame at its origin "
                                    "(49.0109975, 8.4232598, 112.75 m)"),
            std::string::npos)
      << result.stdout_text;
  const auto frames = fake->stored_frames();
  ASSERT_EQ(frames.size(), 10u);
  const Transform3d T_imu_velo = sequence->calib.T_velo_imu->inverse();
  for (size_t k = 0; k < frames.size(); ++k) {
    const auto pose_index = static_cast<size_t>(sequence->scan_frames[40 + k]);
    ExpectPoseEqual(frames[k].t_map_sensor(),
                    ExpectedEnuVeloPose(origin, sequence->oxts[pose_index], T_imu_velo), 1e-9,
                    "frame " + std::to_string(pose_index));
  }
  ASSERT_EQ(sequence->scan_frames[46], 100);
  const v1::Vector3& at_origin = frames[6].t_map_sensor().translation_m();
  // At the origin the local ENU frame is the map's: the OXTS rotation alone turns the lever arm.
  const Eigen::Vector3d expected = (Eigen::AngleAxisd(origin.yaw_rad, Eigen::Vector3d::UnitZ()) *
                                    Eigen::AngleAxisd(origin.pitch_rad, Eigen::Vector3d::UnitY()) *
                                    Eigen::AngleAxisd(origin.roll_rad, Eigen::Vector3d::UnitX())) *
                                   T_imu_velo.translation();
  EXPECT_NEAR(at_origin.x(), expected.x(), 1e-6);
  EXPECT_NEAR(at_origin.y(), expected.y(), 1e-6);
  EXPECT_NEAR(at_origin.z(), expected.z(), 1e-6);
}

// A map whose origin is thousands of km from the data (the 0,0,0 of a map created without
// --origin) gets nothing: mapctl stops before sending, naming map_origin.
TEST(MapctlReplayTest, AMapOriginFarFromTheDataStopsTheReplayBeforeSending) {
  FakeServerOptions options;
  options.map_origin = v1::GeodeticPoint();
  auto fake = StartFake(options);
  ASSERT_NE(fake, nullptr);
  testdata::TempDir temp;
  const RunResult result =
      Mapctl({"replay", testdata::DataPath("kitti-tracking-0000"), "--robot", "car", "--map", "m",
              "--count", "3", "--quiet", "--server", fake->target()},
             temp, kReplayTimeout);
  EXPECT_TRUE(result.exit.ExitedWith(1)) << result.exit.ToString() << result.stderr_text;
  EXPECT_NE(result.stderr_text.find("FAILED_PRECONDITION"), std::string::npos) << result.stderr_text;
  EXPECT_NE(result.stderr_text.find("map_origin"), std::string::npos) << result.stderr_text;
  EXPECT_NE(result.stderr_text.find("--origin"), std::string::npos) << result.stderr_text;
  EXPECT_TRUE(fake->stored_frames().empty());
  // Odometry-only replays send no map pose, so the origin does not matter to them.
  const RunResult odometry =
      Mapctl({"replay", testdata::DataPath("kitti-tracking-0000"), "--robot", "car", "--map", "m",
              "--poses", "odometry", "--count", "2", "--quiet", "--server", fake->target()},
             temp, kReplayTimeout);
  EXPECT_TRUE(odometry.exit.ExitedWith(0)) << odometry.stderr_text;
  EXPECT_EQ(fake->stored_frames().size(), 2u);
}

TEST(MapctlReplayTest, OdometryPosesSendNoMapPose) {
  const std::string root = testdata::DataPath("kitti-tracking-0000");
  auto sequence = readers::OpenKittiTrackingSequence(root);
  ASSERT_TRUE(sequence.ok()) << sequence.status().ToString();
  auto fake = StartFake();
  ASSERT_NE(fake, nullptr);
  testdata::TempDir temp;
  const RunResult result =
      Mapctl({"replay", root, "--robot", "car", "--map", "m", "--poses", "odometry", "--first",
              "10", "--count", "3", "--quiet", "--server", fake->target()},
             temp, kReplayTimeout);
  ASSERT_TRUE(result.exit.ExitedWith(0)) << result.exit.ToString() << result.stderr_text;
  const auto frames = fake->stored_frames();
  ASSERT_EQ(frames.size(), 3u);
  const auto imu_poses = readers::OxtsToPoses(sequence->oxts).T_imu0_imu;
  const Transform3d T_imu_velo = sequence->calib.T_velo_imu->inverse();
  for (size_t k = 0; k < 3; ++k) {
    const auto pose_index = static_cast<size_t>(sequence->scan_frames[10 + k]);
    EXPECT_EQ(frames[k].seq(), k + 1);  // a new trajectory of a fresh robot starts at 1
    EXPECT_FALSE(frames[k].has_t_map_sensor());
    // The GNSS fix still goes along (the server's localizer starts from it).
    ASSERT_TRUE(frames[k].has_gnss());
    EXPECT_EQ(frames[k].gnss().lat_deg(), sequence->oxts[pose_index].lat_deg);
    ExpectPoseEqual(frames[k].t_odom_base(), imu_poses[pose_index], 1e-9, "odom");
    ExpectPoseEqual(frames[k].t_base_sensor(), T_imu_velo, 1e-9, "calib");
  }
}

TEST(MapctlReplayTest, KittiOdometryFolderWithLidarPoses) {
  const std::string root = testdata::DataPath("kitti00-semantic-mini");
  auto camera = readers::ReadKittiOdometryPoses(root + "/poses.txt");
  auto calib = readers::ReadKittiOdometryCalib(root + "/calib.txt");
  ASSERT_TRUE(camera.ok() && calib.ok());
  const auto T_velo0_velo = readers::LidarPosesFromCameraPoses(*camera, calib->T_cam0_velo);
  auto fake = StartFake();
  ASSERT_NE(fake, nullptr);
  testdata::TempDir temp;
  const RunResult result = Mapctl(
      {"replay", root, "--robot", "car", "--map", "m", "--quiet", "--server", fake->target()},
      temp, kReplayTimeout);
  ASSERT_TRUE(result.exit.ExitedWith(0)) << result.exit.ToString() << result.stderr_text;
  // No GNSS: the poses keep the sequence's frame, and mapctl says that this is not ENU.
  EXPECT_NE(result.stdout_text.find("map frame: poses in the sequence's own frame"), std::string::npos)
      << result.stdout_text;
  EXPECT_NE(result.stdout_text.find("not ENU (no GNSS)"), std::string::npos) << result.stdout_text;
  const auto frames = fake->stored_frames();
  ASSERT_EQ(frames.size(), 6u);
  for (size_t i = 0; i < frames.size(); ++i) {
    char name[64];
    std::snprintf(name, sizeof(name), "/velodyne/%06zu.bin", i);
    auto scan = readers::ReadKittiVelodyneBin(root + name);
    ASSERT_TRUE(scan.ok());
    EXPECT_TRUE(frames[i].points() == PointBytes(*scan)) << name;
    ASSERT_TRUE(frames[i].has_t_map_sensor());
    ExpectPoseEqual(frames[i].t_map_sensor(), T_velo0_velo[i], 1e-9, name);
    EXPECT_NEAR(frames[i].timestamp_s(), 0.1 * static_cast<double>(i), 1e-12);
  }
}

TEST(MapctlReplayTest, PcdFolderWithOdometryOnly) {
  testdata::TempDir temp;
  Scan scan;
  scan.points_sensor = {{1.f, 2.f, 3.f, 0.5f}, {4.f, 5.f, 6.f, 0.25f}};
  ASSERT_TRUE(readers::WritePcdBinary(temp.File("a.pcd"), scan).ok());
  scan.points_sensor.push_back({7.f, 8.f, 9.f, 1.f});
  ASSERT_TRUE(readers::WritePcdBinary(temp.File("b.pcd"), scan).ok());
  auto fake = StartFake();
  ASSERT_NE(fake, nullptr);
  const RunResult provided = Mapctl({"replay", temp.path(), "--robot", "r", "--map", "m",
                                     "--poses", "provided", "--server", fake->target()},
                                    temp);
  EXPECT_TRUE(provided.exit.ExitedWith(2)) << provided.exit.ToString();
  EXPECT_NE(provided.stderr_text.find("has no poses"), std::string::npos) << provided.stderr_text;
  const RunResult result = Mapctl(
      {"replay", temp.path(), "--robot", "r", "--map", "m", "--quiet", "--server", fake->target()},
      temp);
  ASSERT_TRUE(result.exit.ExitedWith(0)) << result.exit.ToString() << result.stderr_text;
  const auto frames = fake->stored_frames();
  ASSERT_EQ(frames.size(), 2u);
  EXPECT_EQ(frames[0].point_count(), 2u);
  EXPECT_EQ(frames[1].point_count(), 3u);
  EXPECT_TRUE(frames[1].points() == PointBytes(scan));
  EXPECT_EQ(frames[1].point_encoding(), v1::POINT_ENCODING_INT16_DELTA);
  EXPECT_EQ(frames[1].points_compression(), v1::POINT_COMPRESSION_ZSTD);
}

TEST(MapctlReplayTest, PointEncodingFlagChoosesWhatGoesOnTheWire) {
  testdata::TempDir temp;
  Scan scan;
  scan.points_sensor = {{1.f, 2.f, 3.f, 0.5f}, {4.f, 5.f, 6.f, 0.25f}, {7.f, 8.f, 9.f, 1.f}};
  ASSERT_TRUE(readers::WritePcdBinary(temp.File("a.pcd"), scan).ok());
  {
    auto fake = StartFake();
    ASSERT_NE(fake, nullptr);
    const RunResult result = Mapctl({"replay", temp.path(), "--robot", "r", "--map", "m", "--quiet",
                                     "--point-encoding", "float32", "--server", fake->target()},
                                    temp);
    ASSERT_TRUE(result.exit.ExitedWith(0)) << result.exit.ToString() << result.stderr_text;
    const auto frames = fake->stored_frames();
    ASSERT_EQ(frames.size(), 1u);
    EXPECT_EQ(frames[0].point_encoding(), v1::POINT_ENCODING_FLOAT32);
    EXPECT_EQ(frames[0].points_compression(), v1::POINT_COMPRESSION_NONE);
    EXPECT_TRUE(frames[0].points() == Float32PointBytes(scan));
  }
  {
    auto fake = StartFake();
    ASSERT_NE(fake, nullptr);
    const RunResult result = Mapctl({"replay", temp.path(), "--robot", "r", "--map", "m", "--quiet",
                                     "--point-encoding", "int16", "--server", fake->target()},
                                    temp);
    ASSERT_TRUE(result.exit.ExitedWith(0)) << result.exit.ToString() << result.stderr_text;
    const auto frames = fake->stored_frames();
    ASSERT_EQ(frames.size(), 1u);
    EXPECT_EQ(frames[0].point_encoding(), v1::POINT_ENCODING_INT16);
    EXPECT_EQ(frames[0].points_compression(), v1::POINT_COMPRESSION_NONE);
    EXPECT_EQ(frames[0].points().size(), 3u * 8u);
    EXPECT_FLOAT_EQ(frames[0].point_step_m(), 0.004f);
  }
  const RunResult unknown = Mapctl({"replay", temp.path(), "--robot", "r", "--map", "m", "--point-encoding",
                                    "int8", "--server", "127.0.0.1:1"},
                                   temp);
  EXPECT_TRUE(unknown.exit.ExitedWith(2)) << unknown.exit.ToString();
  EXPECT_NE(unknown.stderr_text.find("--point-encoding"), std::string::npos) << unknown.stderr_text;
}

TEST(MapctlReplayTest, ReconnectsAfterADropAndSendsEverySeqOnce) {
  FakeServerOptions options;
  options.drop_after_stored = 12;
  options.withhold_acks_before_drop = 2;
  auto fake = StartFake(options);
  ASSERT_NE(fake, nullptr);
  testdata::TempDir temp;
  const RunResult result = Mapctl(
      {"replay", testdata::DataPath("kitti-tracking-0000"), "--robot", "car", "--map", "m",
       "--count", "25", "--window", "4", "--server", fake->target()},
      temp, kReplayTimeout);
  ASSERT_TRUE(result.exit.ExitedWith(0)) << result.exit.ToString() << result.stderr_text;
  EXPECT_EQ(StoredSeqs(*fake), Range(1, 25));
  EXPECT_EQ(fake->duplicates_received(), 0u);
  for (const auto& [seq, count] : fake->received_counts()) EXPECT_EQ(count, 1) << "seq " << seq;
  EXPECT_NE(result.stdout_text.find("reconnects 1"), std::string::npos) << result.stdout_text;
}

TEST(MapctlReplayTest, ResumeSkipsDurableFramesAndANewTrajectoryContinuesTheSeqs) {
  auto fake = StartFake();
  ASSERT_NE(fake, nullptr);
  fake->SetLastDurableSeq("car", 5);
  testdata::TempDir temp;
  const std::string root = testdata::DataPath("kitti-tracking-0000");
  const RunResult resumed = Mapctl({"replay", root, "--robot", "car", "--map", "m", "--count",
                                    "8", "--resume", "--quiet", "--server", fake->target()},
                                   temp, kReplayTimeout);
  ASSERT_TRUE(resumed.exit.ExitedWith(0)) << resumed.exit.ToString() << resumed.stderr_text;
  EXPECT_EQ(StoredSeqs(*fake), Range(6, 8));
  EXPECT_TRUE(fake->session_starts().back().resume);
  auto sequence = readers::OpenKittiTrackingSequence(root);
  ASSERT_TRUE(sequence.ok());
  auto sixth = sequence->ReadScan(sequence->scan_frames[5]);
  ASSERT_TRUE(sixth.ok());
  // seq 6 is the source's 6th frame.
  EXPECT_TRUE(fake->stored_frames()[0].points() == PointBytes(*sixth));

  const RunResult fresh = Mapctl({"replay", root, "--robot", "car", "--map", "m", "--count", "2",
                                  "--quiet", "--server", fake->target()},
                                 temp, kReplayTimeout);
  ASSERT_TRUE(fresh.exit.ExitedWith(0)) << fresh.exit.ToString() << fresh.stderr_text;
  EXPECT_EQ(StoredSeqs(*fake), Range(6, 10));
  EXPECT_FALSE(fake->session_starts().back().resume);
  EXPECT_EQ(fake->duplicates_received(), 0u);
}

TEST(MapctlReplayTest, RejectionExitsThreeNamingTheFrame) {
  FakeServerOptions options;
  options.reject_seq = 2;
  auto fake = StartFake(options);
  ASSERT_NE(fake, nullptr);
  testdata::TempDir temp;
  const RunResult result = Mapctl(
      {"replay", testdata::DataPath("kitti00-semantic-mini"), "--robot", "car", "--map", "m",
       "--window", "1", "--quiet", "--server", fake->target()},
      temp, kReplayTimeout);
  EXPECT_TRUE(result.exit.ExitedWith(3)) << result.exit.ToString() << result.stderr_text;
  EXPECT_NE(result.stderr_text.find("frame seq 2 rejected by the server"), std::string::npos)
      << result.stderr_text;
  EXPECT_NE(result.stderr_text.find("fake rejection"), std::string::npos) << result.stderr_text;
}

TEST(MapctlReplayTest, UnreachableServerExitsOne) {
  testdata::TempDir temp;
  auto port = integration::UnusedLocalPort();
  ASSERT_TRUE(port.ok());
  const RunResult result =
      Mapctl({"replay", testdata::DataPath("kitti00-semantic-mini"), "--robot", "car", "--map",
              "m", "--timeout-s", "2", "--server", "127.0.0.1:" + std::to_string(*port)},
             temp);
  EXPECT_TRUE(result.exit.ExitedWith(1)) << result.exit.ToString() << result.stderr_text;
  EXPECT_NE(result.stderr_text.find("UNAVAILABLE"), std::string::npos) << result.stderr_text;
}

struct BadArgs {
  std::vector<std::string> args;
  std::string expected_in_stderr;
};

TEST(MapctlArgumentsTest, BadArgumentsExitTwoWithAClearMessage) {
  testdata::TempDir temp;
  const std::string data = testdata::DataPath("kitti00-semantic-mini");
  const std::vector<BadArgs> cases = {
      {{"replay", data, "--map", "m"}, "--robot"},
      {{"replay", temp.File("nothing"), "--robot", "r", "--map", "m"}, "Path does not exist"},
      {{"replay", temp.path(), "--robot", "r", "--map", "m"}, "not a replay source"},
      {{"replay", data, "--robot", "r", "--map", "m", "--poses", "gps"}, "--poses"},
      {{"replay", data, "--robot", "r", "--map", "m", "--rate", "-1"}, "--rate"},
      {{"replay", data, "--robot", "r", "--map", "m", "--first", "6"}, "only 6 frames"},
      {{"replay", data, "--robot", "r", "--map", "m", "--window", "0"}, "--window"},
      {{"replay", data, "--robot", "r", "--map", "m", "--reconnect-for", "-1"}, "--reconnect-for"},
      {{"replay", data, "--robot", "r", "--map", "m", "--max-reconnects", "-2"}, "--max-reconnects"},
      {{"region", "--map", "m", "--box", "1,2,3,4,5"}, "minx,miny,minz,maxx,maxy,maxz"},
      {{"region", "--map", "m", "--box", "0,0,0,1,-1,1"}, "min must not exceed max"},
      {{"region", "--map", "m", "--box", "0,0,0,1,1,x"}, "--box"},
      {{"costmap", "--map", "m", "--box", "0,0,1,1"}, "--out FILE.pgm|FILE.png or --json"},
      {{"costmap", "--map", "m", "--box", "0,0,1,1", "--out", "x.jpg"}, ".pgm or .png"},
      {{"export", "--map", "m", "--format", "xyz", "--out", "f"}, "--format"},
      {{"maps"}, "subcommand"},
      {{"robots", "register", "r1", "--map", "m", "--role", "boss"}, "--role"},
      {{"pose"}, "--robot"},
  };
  for (const BadArgs& c : cases) {
    const RunResult result = Mapctl(c.args, temp);
    std::string joined;
    for (const std::string& a : c.args) joined += a + " ";
    EXPECT_TRUE(result.exit.ExitedWith(2)) << joined << ": " << result.exit.ToString();
    EXPECT_NE(result.stderr_text.find(c.expected_in_stderr), std::string::npos)
        << joined << ": " << result.stderr_text;
  }
}

TEST(MapctlArgumentsTest, ReplayHelpNamesTheReconnectOptionsAndTheDefault) {
  testdata::TempDir temp;
  const RunResult help = Mapctl({"replay", "--help"}, temp);
  ASSERT_TRUE(help.exit.ExitedWith(0)) << help.exit.ToString();
  EXPECT_NE(help.stdout_text.find("--reconnect-for SECONDS"), std::string::npos) << help.stdout_text;
  EXPECT_NE(help.stdout_text.find("=300"), std::string::npos) << help.stdout_text;
  EXPECT_NE(help.stdout_text.find("--max-reconnects"), std::string::npos) << help.stdout_text;
}

TEST(MapctlQueryTest, RegionPrintsJsonAndWritesPly) {
  auto fake = StartFake();
  ASSERT_NE(fake, nullptr);
  v1::GetRegionResponse response;
  response.set_map_version(3);
  response.mutable_cells()->set_count(2);
  response.mutable_cells()->set_cell_size_m(0.2);
  const std::vector<PackedCell> cells = {{1.1f, 2.2f, 3.3f, 0.9f, 0.5f, 0.25f, 0.25f, 17u},
                                         {-1.f, 0.f, 0.5f, 0.1f, 1.f, 0.f, 0.f, 0u}};
  response.mutable_cells()->set_data(EncodePackedCells(cells));
  fake->SetRegionResponse(response);
  testdata::TempDir temp;
  const std::string ply = temp.File("cells.ply");
  const RunResult result = Mapctl({"region", "--map", "m", "--box", "-5,-5,-5,5,5,5", "--json",
                                   "--ply", ply, "--server", fake->target()},
                                  temp);
  ASSERT_TRUE(result.exit.ExitedWith(0)) << result.exit.ToString() << result.stderr_text;
  const auto json = nlohmann::json::parse(result.stdout_text);
  EXPECT_EQ(json["map_version"], 3);
  ASSERT_EQ(json["cells"].size(), 2u);
  EXPECT_FLOAT_EQ(json["cells"][0]["center_m"][1].get<float>(), 2.2f);
  EXPECT_FLOAT_EQ(json["cells"][0]["p_movable"].get<float>(), 0.25f);
  EXPECT_EQ(json["cells"][0]["last_break_scan"], 17);
  EXPECT_DOUBLE_EQ(fake->last_region_request().box_map().min_m().x(), -5.0);

  auto bytes = testdata::ReadFile(ply);
  ASSERT_TRUE(bytes.ok());
  const std::string header_end = "end_header\n";
  const size_t body = bytes->find(header_end);
  ASSERT_NE(body, std::string::npos);
  EXPECT_NE(bytes->find("element vertex 2\n"), std::string::npos);
  EXPECT_EQ(bytes->substr(body + header_end.size()), EncodePackedCells(cells));
}

TEST(MapctlQueryTest, CostmapWritesPgmPngAndJson) {
  auto fake = StartFake();
  ASSERT_NE(fake, nullptr);
  v1::GetCostmapResponse response;
  response.set_resolution_m(0.5);
  response.set_width(2);
  response.set_height(2);
  // Row 0 (min y): free, occupied; row 1: unknown, half.
  response.set_occupancy(std::string{0, 100, '\xff', 50});
  response.set_dominant_type(std::string{0, 1, 0, 2});
  fake->SetCostmapResponse(response);
  testdata::TempDir temp;
  const RunResult pgm = Mapctl({"costmap", "--map", "m", "--box", "0,0,1,1", "--out",
                                temp.File("c.pgm"), "--server", fake->target()},
                               temp);
  ASSERT_TRUE(pgm.exit.ExitedWith(0)) << pgm.exit.ToString() << pgm.stderr_text;
  auto image = testdata::ReadFile(temp.File("c.pgm"));
  ASSERT_TRUE(image.ok());
  ASSERT_GE(image->size(), 4u);
  EXPECT_EQ(image->substr(0, 3), "P5\n");
  // North up: the first image row is map row 1 (unknown 205, half 127), then row 0.
  EXPECT_EQ(image->substr(image->size() - 4), (std::string{'\xcd', '\x7f', '\xfe', '\x00'}));

  const RunResult png = Mapctl({"costmap", "--map", "m", "--box", "0,0,1,1", "--out",
                                temp.File("c.png"), "--json", "--server", fake->target()},
                               temp);
  ASSERT_TRUE(png.exit.ExitedWith(0)) << png.exit.ToString() << png.stderr_text;
  auto png_bytes = testdata::ReadFile(temp.File("c.png"));
  ASSERT_TRUE(png_bytes.ok());
  EXPECT_EQ(png_bytes->substr(0, 8), "\x89PNG\r\n\x1a\n");
  EXPECT_NE(png_bytes->find(std::string{'\0', '\xcd', '\x7f', '\0', '\xfe', '\x00'}),
            std::string::npos);
  const auto json = nlohmann::json::parse(png.stdout_text);
  EXPECT_EQ(json["occupancy"], (std::vector<int>{0, 100, 255, 50}));
  EXPECT_EQ(json["width"], 2);
}

TEST(MapctlQueryTest, MapsRobotsPoseAndExport) {
  auto fake = StartFake();
  ASSERT_NE(fake, nullptr);
  testdata::TempDir temp;
  const std::string server = fake->target();
  RunResult r = Mapctl({"maps", "create", "city", "--origin", "48,11,500", "--server", server}, temp);
  ASSERT_TRUE(r.exit.ExitedWith(0)) << r.stderr_text;
  EXPECT_EQ(nlohmann::json::parse(r.stdout_text)["origin"]["lat_deg"], 48.0);
  r = Mapctl({"maps", "create", "city", "--server", server}, temp);
  EXPECT_TRUE(r.exit.ExitedWith(1));
  EXPECT_NE(r.stderr_text.find("ALREADY_EXISTS"), std::string::npos) << r.stderr_text;
  r = Mapctl({"robots", "register", "car1", "--map", "city", "--server", server}, temp);
  ASSERT_TRUE(r.exit.ExitedWith(0)) << r.stderr_text;
  EXPECT_EQ(r.stdout_text, "token-car1\n");
  r = Mapctl({"robots", "list", "--server", server}, temp);
  ASSERT_TRUE(r.exit.ExitedWith(0)) << r.stderr_text;
  EXPECT_EQ(nlohmann::json::parse(r.stdout_text)[0]["role"], "mapper");
  r = Mapctl({"maps", "list", "--server", server, "--token", "secret"}, temp);
  ASSERT_TRUE(r.exit.ExitedWith(0)) << r.stderr_text;
  EXPECT_EQ(nlohmann::json::parse(r.stdout_text).size(), 1u);
  EXPECT_EQ(fake->last_authorization(), "Bearer secret");
  r = Mapctl({"pose", "--robot", "car1", "--server", server}, temp);
  EXPECT_TRUE(r.exit.ExitedWith(1));
  EXPECT_NE(r.stderr_text.find("NOT_FOUND"), std::string::npos) << r.stderr_text;
  fake->SetExport("OCTOMAP-BYTES", 4);
  r = Mapctl({"export", "--map", "city", "--format", "bt", "--out", temp.File("m.bt"), "--server",
              server},
             temp);
  ASSERT_TRUE(r.exit.ExitedWith(0)) << r.stderr_text;
  auto exported = testdata::ReadFile(temp.File("m.bt"));
  ASSERT_TRUE(exported.ok());
  EXPECT_EQ(*exported, "OCTOMAP-BYTES");
  r = Mapctl({"maps", "delete", "city", "--server", server}, temp);
  EXPECT_TRUE(r.exit.ExitedWith(0)) << r.stderr_text;
}

}  // namespace
}  // namespace mapserver
