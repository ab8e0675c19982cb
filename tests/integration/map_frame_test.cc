// The map frame is ENU at the map origin, end to end with the real binaries:
// (a) `mapctl replay` of the real kitti-tracking-0000 frames with their OXTS poses into a map
//     whose origin is the fix of frame 100 (not the first replayed frame, 54): for every frame
//     the server's base_geodetic lies within 0.5 m of the frame's own OXTS fix (geodesic
//     distance), where the old poses (the devkit frame of the first OXTS record) were metres off;
// (b) the real OXTS of KITTI drive 2011_09_30_0028 with small SYNTHETIC scans (the drive's scans
//     are not in the data) sent through IngestSession and the client's ENU helpers into a map
//     with the real Karlsruhe OSM extract: the server's driven path lies on the map's vehicle
//     roads (roads.geojson?frame=map; median < 2 m, p95 < 5 m), and the same check fails for the
//     unconverted poses.
// Both use the all-static estimator: the poses are under test, not the dynamics.
#include <GeographicLib/Geodesic.hpp>
#include <GeographicLib/LocalCartesian.hpp>
#include <gtest/gtest.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <limits>
#include <map>
#include <numbers>
#include <string>
#include <thread>
#include <vector>

#include "client/ingest_session.h"
#include "client/map_client.h"
#include "client/map_frame.h"
#include "readers/kitti_oxts.h"
#include "readers/kitti_tracking.h"
#include "tests/integration/server_process.h"
#include "tests/testdata/testdata.h"

// After the Eigen-using headers (resolv.h's `_res` macro).
#include <httplib.h>
#include <nlohmann/json.hpp>

namespace mapserver::integration {
namespace {

using namespace ::mapserver::client;  // the client library these tests drive

using nlohmann::json;

// Fast frames: the test sends a few hundred small ones.
constexpr const char* kConfigExtra =
    R"("dynamics": {"estimator": "all-static"}, "limits": {"max_frames_per_s": 1000})";

double GeodesicDistanceM(double lat1, double lon1, double lat2, double lon2) {
  double s12_m = 0.0;
  GeographicLib::Geodesic::WGS84().Inverse(lat1, lon1, lat2, lon2, s12_m);
  return s12_m;
}

double Percentile(std::vector<double> values, double q) {
  if (values.empty()) return std::nan("");
  std::sort(values.begin(), values.end());
  const auto at = static_cast<size_t>(std::round(q * static_cast<double>(values.size() - 1)));
  return values[at];
}

json GetJson(int http_port, const std::string& path) {
  httplib::Client http("127.0.0.1", http_port);
  http.set_read_timeout(30, 0);
  const httplib::Headers viewer = {{"Authorization", std::string("Bearer ") + kTestViewerToken}};
  auto response = http.Get(path, viewer);
  EXPECT_TRUE(response && response->status == 200)
      << path << ": " << (response ? response->body : "no answer");
  if (!response || response->status != 200) return json();
  return json::parse(response->body);
}

// The robot's poses by seq, once the server has one for each of `frames` seqs.
std::map<uint64_t, json> WaitForTrajectory(int http_port, const std::string& robot_id, size_t frames) {
  std::map<uint64_t, json> by_seq;
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(120);
  while (std::chrono::steady_clock::now() < deadline) {
    const json track = GetJson(http_port, "/api/v1/robots/" + robot_id + "/trajectory?max_poses=100000");
    by_seq.clear();
    if (track.contains("poses")) {
      for (const json& pose : track["poses"]) by_seq[pose["seq"].get<uint64_t>()] = pose;
    }
    if (by_seq.size() >= frames) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(200));
  }
  return by_seq;
}

// mapctl replay --dry-run: what a replay would send, read from the source alone. The server
// address is one nothing listens on: a dry run must not connect.
TEST(MapFrameTest, ReplayDryRunDescribesTheSourceAndSendsNothing) {
  const std::string root = testdata::DataPath("kitti-tracking-0000");
  const testdata::TempDir dir;
  auto dry = RunProcess(BinPath("mapctl"),
                        {"replay", root, "--dry-run", "--first", "10", "--count", "20", "--server", "127.0.0.1:1"},
                        dir.path(), std::chrono::minutes(1));
  ASSERT_TRUE(dry.ok()) << dry.status().ToString();
  ASSERT_TRUE(dry->exit.ExitedWith(0)) << dry->exit.ToString() << dry->stderr_text;
  const std::string& out = dry->stdout_text;
  EXPECT_NE(out.find("source: KITTI tracking sequence 0000 (100 scans)"), std::string::npos) << out;
  EXPECT_NE(out.find("frames: 100 in the source; would send positions 10..29 (20 frames)"), std::string::npos) << out;
  EXPECT_NE(out.find("time: "), std::string::npos) << out;
  EXPECT_NE(out.find("(2.0 s)"), std::string::npos) << out;  // 19 frame intervals at ~10 Hz: 1.97 s
  EXPECT_NE(out.find("gnss: yes, first fix 49.0"), std::string::npos) << out;
  EXPECT_NE(out.find("calibration: sensor on the base at"), std::string::npos) << out;
  EXPECT_NE(out.find("laser rings"), std::string::npos) << out;  // listed as missing

  auto no_robot = RunProcess(BinPath("mapctl"), {"replay", root, "--server", "127.0.0.1:1"}, dir.path(),
                             std::chrono::minutes(1));
  ASSERT_TRUE(no_robot.ok());
  EXPECT_TRUE(no_robot->exit.ExitedWith(2)) << no_robot->exit.ToString();
  EXPECT_NE(no_robot->stderr_text.find("--robot and --map are required"), std::string::npos) << no_robot->stderr_text;
}

// (a) ---------------------------------------------------------------------------------------

TEST(MapFrameTest, ReplayedTrackingFramesHaveTheirOxtsFixAsBaseGeodetic) {
  const std::string root = testdata::DataPath("kitti-tracking-0000");
  auto sequence = readers::OpenKittiTrackingSequence(root);
  ASSERT_TRUE(sequence.ok()) << sequence.status().ToString();
  const testdata::TempDir dir;
  auto server = ServerProcess::Start(dir.path(), TestServerConfig(dir.File("var"), kConfigExtra));
  ASSERT_TRUE(server.ok()) << server.status().message();
  auto admin = MapClient::Connect((*server)->grpc_target(), WithToken(kTestAdminToken));
  ASSERT_TRUE(admin.ok());
  // The origin: the fix of drive frame 100, the middle of the replayed frames 54..153.
  const readers::OxtsRecord& origin = sequence->oxts[100];
  MapSpec spec;
  spec.map_id = "karlsruhe";
  spec.origin = Geodetic{origin.lat_deg, origin.lon_deg, origin.alt_m};
  ASSERT_TRUE(admin->CreateMap(spec).ok());
  auto token = admin->RegisterRobot("car", "karlsruhe", RobotRole::kMapper);
  ASSERT_TRUE(token.ok()) << token.status().ToString();

  const size_t frames = sequence->scan_frames.size();
  auto replay = RunProcess(BinPath("mapctl"),
                           {"replay", root, "--robot", "car", "--map", "karlsruhe", "--quiet",
                            "--server", (*server)->grpc_target(), "--token", *token},
                           dir.path(), std::chrono::minutes(4));
  ASSERT_TRUE(replay.ok()) << replay.status().ToString();
  ASSERT_TRUE(replay->exit.ExitedWith(0)) << replay->exit.ToString() << replay->stderr_text;
  EXPECT_NE(replay->stdout_text.find("map frame: poses in the map's ENU frame at its origin"),
            std::string::npos)
      << replay->stdout_text;
  EXPECT_NE(replay->stdout_text.find("acked " + std::to_string(frames)), std::string::npos)
      << replay->stdout_text;

  const std::map<uint64_t, json> poses = WaitForTrajectory((*server)->http_port(), "car", frames);
  ASSERT_EQ(poses.size(), frames);
  // The poses the replay sent before the fix (the devkit's Mercator frame of OXTS record 0,
  // taken as the map frame), read back through the same projection as the server's.
  const GeographicLib::LocalCartesian at_origin(origin.lat_deg, origin.lon_deg, origin.alt_m);
  const readers::OxtsPoses oxts_poses = readers::OxtsToPoses(sequence->oxts);
  double max_error_m = 0.0, sum_error_m = 0.0, max_old_error_m = 0.0;
  for (size_t i = 0; i < frames; ++i) {
    const int frame = sequence->scan_frames[i];
    const readers::OxtsRecord& fix = sequence->oxts[static_cast<size_t>(frame)];
    const auto it = poses.find(i + 1);
    ASSERT_NE(it, poses.end()) << "no pose for seq " << i + 1;
    const json& pose = it->second;
    EXPECT_EQ(pose["source"], "POSE_SOURCE_PROVIDED");
    ASSERT_TRUE(pose.contains("base_geodetic")) << pose.dump();
    const double error_m =
        GeodesicDistanceM(pose["base_geodetic"]["lat_deg"].get<double>(),
                          pose["base_geodetic"]["lon_deg"].get<double>(), fix.lat_deg, fix.lon_deg);
    EXPECT_LT(error_m, 0.5) << "frame " << frame;
    EXPECT_NEAR(pose["base_geodetic"]["alt_m"].get<double>(), fix.alt_m, 0.5) << "frame " << frame;
    max_error_m = std::max(max_error_m, error_m);
    sum_error_m += error_m;

    const Eigen::Vector3d old_base = oxts_poses.T_imu0_imu[static_cast<size_t>(frame)].translation();
    double lat = 0.0, lon = 0.0, alt = 0.0;
    at_origin.Reverse(old_base.x(), old_base.y(), old_base.z(), lat, lon, alt);
    max_old_error_m = std::max(max_old_error_m, GeodesicDistanceM(lat, lon, fix.lat_deg, fix.lon_deg));
  }
  std::printf("map frame (a): %zu real frames, origin at frame 100's fix: base_geodetic vs OXTS "
              "fix max %.2g m, mean %.2g m; unconverted poses: max %.1f m\n",
              frames, max_error_m, sum_error_m / static_cast<double>(frames), max_old_error_m);
  // The old frame would have failed this test by far (the issue measured 16-29 m).
  EXPECT_GT(max_old_error_m, 10.0);
  ASSERT_TRUE((*server)->Stop().ok());
}

// A map created without an origin takes the first GNSS fix the replay sends (that of its first
// frame, at which the replay converts): afterwards it has that origin, and the poses' geodetic
// positions are the frames' fixes as in (a).
TEST(MapFrameTest, AMapWithoutAnOriginTakesTheFirstFixAndTheFramesLandOnTheirFixes) {
  const std::string root = testdata::DataPath("kitti-tracking-0000");
  auto sequence = readers::OpenKittiTrackingSequence(root);
  ASSERT_TRUE(sequence.ok()) << sequence.status().ToString();
  const testdata::TempDir dir;
  auto server = ServerProcess::Start(dir.path(), TestServerConfig(dir.File("var"), kConfigExtra));
  ASSERT_TRUE(server.ok()) << server.status().message();
  auto admin = MapClient::Connect((*server)->grpc_target(), WithToken(kTestAdminToken));
  ASSERT_TRUE(admin.ok());
  MapSpec spec;
  spec.map_id = "bare";
  auto created = admin->CreateMap(spec);
  ASSERT_TRUE(created.ok()) << created.status().ToString();
  EXPECT_FALSE(created->origin.has_value());
  auto token = admin->RegisterRobot("car", "bare", RobotRole::kMapper);
  ASSERT_TRUE(token.ok());
  constexpr size_t kFrames = 10;
  auto replay = RunProcess(BinPath("mapctl"),
                           {"replay", root, "--robot", "car", "--map", "bare", "--quiet", "--count",
                            std::to_string(kFrames), "--server", (*server)->grpc_target(), "--token", *token},
                           dir.path(), std::chrono::minutes(2));
  ASSERT_TRUE(replay.ok()) << replay.status().ToString();
  ASSERT_TRUE(replay->exit.ExitedWith(0)) << replay->exit.ToString() << replay->stderr_text;
  EXPECT_NE(replay->stdout_text.find("map frame: the map has no origin yet"), std::string::npos) << replay->stdout_text;

  const readers::OxtsRecord& first = sequence->oxts[static_cast<size_t>(sequence->scan_frames.front())];
  auto maps = admin->ListMaps();
  ASSERT_TRUE(maps.ok());
  ASSERT_EQ(maps->size(), 1u);
  ASSERT_TRUE(maps->front().origin.has_value());
  EXPECT_DOUBLE_EQ(maps->front().origin->lat_deg, first.lat_deg);
  EXPECT_DOUBLE_EQ(maps->front().origin->lon_deg, first.lon_deg);
  EXPECT_DOUBLE_EQ(maps->front().origin->alt_m, first.alt_m);
  const std::map<uint64_t, json> poses = WaitForTrajectory((*server)->http_port(), "car", kFrames);
  ASSERT_EQ(poses.size(), kFrames);
  for (size_t i = 0; i < kFrames; ++i) {
    const readers::OxtsRecord& fix = sequence->oxts[static_cast<size_t>(sequence->scan_frames[i])];
    const json& pose = poses.at(i + 1);
    ASSERT_TRUE(pose.contains("base_geodetic")) << pose.dump();
    EXPECT_LT(GeodesicDistanceM(pose["base_geodetic"]["lat_deg"].get<double>(),
                                pose["base_geodetic"]["lon_deg"].get<double>(), fix.lat_deg, fix.lon_deg),
              0.5)
        << "seq " << i + 1;
  }
  // The origin survives a restart (it is stored with the map record).
  ASSERT_TRUE((*server)->Stop().ok());
  auto again = ServerProcess::Start(dir.path(), TestServerConfig(dir.File("var"), kConfigExtra));
  ASSERT_TRUE(again.ok()) << again.status().message();
  auto admin_again = MapClient::Connect((*again)->grpc_target(), WithToken(kTestAdminToken));
  ASSERT_TRUE(admin_again.ok());
  auto maps_again = admin_again->ListMaps();
  ASSERT_TRUE(maps_again.ok());
  ASSERT_TRUE(maps_again->front().origin.has_value());
  EXPECT_DOUBLE_EQ(maps_again->front().origin->lat_deg, first.lat_deg);
  ASSERT_TRUE((*again)->Stop().ok());
}

// (b) ---------------------------------------------------------------------------------------

struct Polyline {
  std::vector<Eigen::Vector2d> points_map;
};

double DistanceToSegment(const Eigen::Vector2d& p, const Eigen::Vector2d& a, const Eigen::Vector2d& b) {
  const Eigen::Vector2d ab = b - a;
  const double length2 = ab.squaredNorm();
  const double t = length2 > 0.0 ? std::clamp((p - a).dot(ab) / length2, 0.0, 1.0) : 0.0;
  return (a + t * ab - p).norm();
}

double DistanceToRoads(const Eigen::Vector2d& p_map, const std::vector<Polyline>& roads) {
  double best = std::numeric_limits<double>::infinity();
  for (const Polyline& road : roads) {
    for (size_t k = 1; k < road.points_map.size(); ++k) {
      best = std::min(best, DistanceToSegment(p_map, road.points_map[k - 1], road.points_map[k]));
    }
  }
  return best;
}

// A SYNTHETIC scan (the drive's real scans are not in the data): 90 points on a 12 m circle
// around the sensor, 1.7 m below it, like a ground ring.
Scan SyntheticRingScan(double timestamp_s) {
  Scan scan;
  scan.timestamp_s = timestamp_s;
  scan.sensor_id = "synthetic-ring";
  for (int k = 0; k < 90; ++k) {
    const double angle = 2.0 * std::numbers::pi * k / 90.0;
    scan.points_sensor.push_back({static_cast<float>(12.0 * std::cos(angle)),
                                  static_cast<float>(12.0 * std::sin(angle)), -1.7f, 0.3f});
  }
  return scan;
}

TEST(MapFrameTest, SyntheticScansWithRealOxtsPosesDriveOnTheOsmRoads) {
  auto oxts = readers::ReadKittiOxtsDir(
      testdata::DataPath("gps/kitti_raw_oxts/2011_09_30_drive_0028_oxts"));
  ASSERT_TRUE(oxts.ok()) << oxts.status().ToString();
  // Every 10th of the 5177 fixes (one per second of the drive): ~520 frames.
  constexpr size_t kStride = 10;
  std::vector<readers::OxtsRecord> fixes;
  for (size_t i = 0; i < oxts->size(); i += kStride) fixes.push_back((*oxts)[i]);
  ASSERT_GT(fixes.size(), 500u);

  const testdata::TempDir dir;
  auto server = ServerProcess::Start(dir.path(), TestServerConfig(dir.File("var"), kConfigExtra));
  ASSERT_TRUE(server.ok()) << server.status().message();
  auto admin = MapClient::Connect((*server)->grpc_target(), WithToken(kTestAdminToken));
  ASSERT_TRUE(admin.ok());
  MapSpec spec;
  spec.map_id = "weiherfeld";
  spec.origin = Geodetic{fixes[0].lat_deg, fixes[0].lon_deg, fixes[0].alt_m};
  spec.osm_path = testdata::DataPath("osm/OSM_2011_09_30_drive_0028_small.xml");
  auto created = admin->CreateMap(spec);
  ASSERT_TRUE(created.ok()) << created.status().ToString();
  ASSERT_TRUE(created->has_road_network);
  auto token = admin->RegisterRobot("synthetic-car", "weiherfeld", RobotRole::kMapper);
  ASSERT_TRUE(token.ok());
  auto client = MapClient::Connect((*server)->grpc_target(), WithToken(*token));
  ASSERT_TRUE(client.ok());

  IngestOptions options;
  options.robot_id = "synthetic-car";
  options.map_id = "weiherfeld";
  options.max_in_flight = 16;
  auto session = IngestSession::Open(*client, options);
  ASSERT_TRUE(session.ok()) << session.status().ToString();
  const Geodetic first_fix{fixes[0].lat_deg, fixes[0].lon_deg, fixes[0].alt_m};
  auto map_frame = SessionMapFrame(**session, first_fix);
  ASSERT_TRUE(map_frame.ok()) << map_frame.status().ToString();
  // The session reports the map's origin (the server fills SessionAccepted.map_origin).
  ASSERT_TRUE((*session)->map_origin().has_value());
  EXPECT_DOUBLE_EQ((*session)->map_origin()->lat_deg, fixes[0].lat_deg);
  // A SYNTHETIC mount of the LiDAR on the IMU (base): ahead of and above it.
  Transform3d T_base_sensor = Transform3d::Identity();
  T_base_sensor.translation() = Eigen::Vector3d(0.8, 0.0, 0.9);
  for (size_t i = 0; i < fixes.size(); ++i) {
    const readers::OxtsRecord& r = fixes[i];
    IngestFrame frame;
    frame.seq = i + 1;
    frame.scan = SyntheticRingScan(r.timestamp_s);
    frame.T_base_sensor = T_base_sensor;
    const InsPose pose{{r.lat_deg, r.lon_deg, r.alt_m}, r.roll_rad, r.pitch_rad, r.yaw_rad};
    ASSERT_TRUE(SetPoseFromIns(*map_frame, pose, r.pos_accuracy_m, &frame).ok());
    const Status sent = (*session)->Send(std::move(frame));
    ASSERT_TRUE(sent.ok()) << sent.ToString();
  }
  const Status finished = (*session)->Finish(120.0);
  ASSERT_TRUE(finished.ok()) << finished.ToString();
  EXPECT_EQ((*session)->progress().frames_acked, fixes.size());

  const int http_port = (*server)->http_port();
  const std::map<uint64_t, json> poses = WaitForTrajectory(http_port, "synthetic-car", fixes.size());
  ASSERT_EQ(poses.size(), fixes.size());
  const json roads_json = GetJson(http_port, "/api/v1/maps/weiherfeld/roads.geojson?frame=map");
  ASSERT_EQ(roads_json["frame"], "map");
  std::vector<Polyline> roads;
  for (const json& feature : roads_json["features"]) {
    if (feature["properties"]["layer"] != "vehicle") continue;
    Polyline road;
    for (const json& c : feature["geometry"]["coordinates"]) {
      road.points_map.emplace_back(c[0].get<double>(), c[1].get<double>());
    }
    roads.push_back(std::move(road));
  }
  ASSERT_GT(roads.size(), 20u);

  // The driven path as the server has it, and as it would be without the conversion (the
  // devkit's Mercator frame of the first record, which the replay used to send).
  const readers::OxtsPoses unconverted = readers::OxtsToPoses(fixes);
  std::vector<double> distance_m, unconverted_distance_m;
  double max_geodetic_error_m = 0.0;
  for (size_t i = 0; i < fixes.size(); ++i) {
    const json& pose = poses.at(i + 1);
    const Eigen::Vector2d base_map(pose["x"].get<double>(), pose["y"].get<double>());
    distance_m.push_back(DistanceToRoads(base_map, roads));
    unconverted_distance_m.push_back(
        DistanceToRoads(unconverted.T_imu0_imu[i].translation().head<2>(), roads));
    max_geodetic_error_m = std::max(
        max_geodetic_error_m,
        GeodesicDistanceM(pose["base_geodetic"]["lat_deg"].get<double>(),
                          pose["base_geodetic"]["lon_deg"].get<double>(), fixes[i].lat_deg,
                          fixes[i].lon_deg));
  }
  const double median_m = Percentile(distance_m, 0.5), p95_m = Percentile(distance_m, 0.95);
  const double old_median_m = Percentile(unconverted_distance_m, 0.5);
  const double old_p95_m = Percentile(unconverted_distance_m, 0.95);
  std::printf("map frame (b): %zu real OXTS fixes of drive 0028 with SYNTHETIC scans: distance "
              "of the server's poses to the OSM vehicle roads median %.2f m, p95 %.2f m "
              "(unconverted poses: median %.1f m, p95 %.1f m); base_geodetic vs fix max %.2g m\n",
              fixes.size(), median_m, p95_m, old_median_m, old_p95_m, max_geodetic_error_m);
  EXPECT_LT(median_m, 2.0);
  EXPECT_LT(p95_m, 5.0);
  EXPECT_LT(max_geodetic_error_m, 0.5);
  // The same check fails without the conversion: the conversion is what puts the path on the roads.
  EXPECT_FALSE(old_median_m < 2.0 && Percentile(unconverted_distance_m, 0.95) < 5.0);
  EXPECT_GT(old_median_m, 5.0);
  ASSERT_TRUE((*server)->Stop().ok());
}

}  // namespace
}  // namespace mapserver::integration
