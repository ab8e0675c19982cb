// The main path of the server over real loopback gRPC with the real binaries: `mapctl replay`
// streams the real kitti-tracking-0000 scans (poses from OXTS) into `mapserver`; then the map,
// the pose, the costmap and the change stream are checked against the data's own labels, and a
// server killed with SIGKILL during replays recovers every acknowledged frame exactly once.
#include <gtest/gtest.h>

#include <atomic>
#include <csignal>
#include <map>
#include <random>
#include <set>
#include <thread>
#include <tuple>

#include "client/map_client.h"
#include "client/map_frame.h"
#include "proto/convert.h"
#include "readers/kitti_boxes.h"
#include "readers/kitti_tracking.h"
#include "server/core/mapping/multi_class_map.h"
#include "tests/integration/server_process.h"
#include "tests/testdata/testdata.h"

// After the Eigen-using headers (resolv.h's `_res` macro).
#include <httplib.h>
#include <nlohmann/json.hpp>

namespace mapserver {
namespace {

using namespace ::mapserver::client;  // the client library these tests drive

using integration::BinPath;
using integration::RunProcess;
using integration::RunResult;
using integration::ServerProcess;
using integration::WaitForMapVersion;
using integration::TestServerConfig;

std::string TrackingDir() { return testdata::DataPath("kitti-tracking-0000"); }

// The map origin of these tests: the OXTS fix of the first scan (drive frame 54), as
// `mapctl maps create --origin`.
std::string OriginArg(const readers::KittiTrackingSequence& seq) {
  const readers::OxtsRecord& r = seq.oxts.at(static_cast<size_t>(seq.scan_frames.front()));
  char text[96];
  // %.17g: the server parses back the very doubles that MapVeloPoses converts at.
  std::snprintf(text, sizeof(text), "%.17g,%.17g,%.17g", r.lat_deg, r.lon_deg, r.alt_m);
  return text;
}

// The Velodyne poses `mapctl replay` sends, per drive frame: the OXTS poses converted into the
// map's ENU frame at OriginArg's fix (client/map_frame.h), times T_imu_velo.
std::vector<Transform3d> MapVeloPoses(const readers::KittiTrackingSequence& seq) {
  const readers::OxtsRecord& o = seq.oxts.at(static_cast<size_t>(seq.scan_frames.front()));
  auto map_frame = EnuMapFrame::AtOrigin({o.lat_deg, o.lon_deg, o.alt_m});
  EXPECT_TRUE(map_frame.ok());
  const Transform3d T_imu_velo = seq.calib.T_velo_imu->inverse();
  std::vector<Transform3d> T_map_velo;
  for (const readers::OxtsRecord& r : seq.oxts) {
    auto T_map_imu = map_frame->T_map_base({{r.lat_deg, r.lon_deg, r.alt_m}, r.roll_rad, r.pitch_rad, r.yaw_rad});
    EXPECT_TRUE(T_map_imu.ok());
    T_map_velo.push_back(*T_map_imu * T_imu_velo);
  }
  return T_map_velo;
}

// Runs mapctl with `args` (plus --server and, unless args has one, the admin token) and returns
// its result.
RunResult Mapctl(const ServerProcess& server, std::vector<std::string> args, const std::string& scratch,
                 std::chrono::milliseconds timeout = std::chrono::minutes(5)) {
  args.push_back("--server");
  args.push_back(server.grpc_target());
  if (std::find(args.begin(), args.end(), "--token") == args.end()) {
    args.push_back("--token");
    args.push_back(integration::kTestAdminToken);
  }
  StatusOr<RunResult> r = RunProcess(BinPath("mapctl"), args, scratch, timeout);
  EXPECT_TRUE(r.ok()) << r.status().message();
  return r.ok() ? *r : RunResult{};
}

struct CellKey {
  int32_t x, y, z;
  bool operator<(const CellKey& o) const { return std::tie(x, y, z) < std::tie(o.x, o.y, o.z); }
};
CellKey CellOf(const Eigen::Vector3d& p, double voxel) {
  return {static_cast<int32_t>(std::floor(p.x() / voxel)), static_cast<int32_t>(std::floor(p.y() / voxel)),
          static_cast<int32_t>(std::floor(p.z() / voxel))};
}

TEST(IngestIntegrationTest, ReplayedTrackingScansGiveMovableParkedCarsPosesCostmapAndChanges) {
  const testdata::TempDir dir;
  auto seq = readers::OpenKittiTrackingSequence(TrackingDir());
  ASSERT_TRUE(seq.ok());
  const std::vector<Transform3d> T_map_velo = MapVeloPoses(*seq);
  auto server = ServerProcess::Start(dir.path(), TestServerConfig(dir.File("var")));
  ASSERT_TRUE(server.ok()) << server.status().message();
  ASSERT_TRUE(Mapctl(**server, {"maps", "create", "kitti", "--origin", OriginArg(*seq)}, dir.path()).exit.ExitedWith(0));
  const RunResult registered = Mapctl(**server, {"robots", "register", "car1", "--map", "kitti"}, dir.path());
  ASSERT_TRUE(registered.exit.ExitedWith(0));
  // The robot streams with its own token (printed by `robots register`); queries use a viewer's.
  std::string robot_token = registered.stdout_text;
  while (!robot_token.empty() && std::isspace(static_cast<unsigned char>(robot_token.back()))) robot_token.pop_back();
  ASSERT_EQ(robot_token.size(), 4u + 64u) << registered.stdout_text;  // "ms1_" + 256 random bits in hex
  EXPECT_EQ(robot_token.rfind("ms1_", 0), 0u) << robot_token;
  auto client = MapClient::Connect((*server)->grpc_target(), integration::WithToken(integration::kTestViewerToken));
  ASSERT_TRUE(client.ok());

  // The change stream, from version 0, while the frames arrive.
  std::mutex changes_mutex;
  std::set<std::tuple<int32_t, int32_t, int32_t>> changed_blocks;
  std::atomic<bool> stop{false};
  std::thread changes([&] {
    (void)client->StreamChanges("kitti", 0, [&](const BlockChange& c) {
      std::lock_guard lock(changes_mutex);
      changed_blocks.insert({c.bx, c.by, c.bz});
      return !stop.load();
    });
  });

  // The pose stream, while the frames arrive: one live pose per integrated frame.
  std::mutex poses_mutex;
  std::set<uint64_t> streamed_seqs;
  std::thread poses([&] {
    (void)client->StreamPoses({"car1"}, [&](const Pose& p) {
      std::lock_guard lock(poses_mutex);
      streamed_seqs.insert(p.seq);
      return !stop.load() && p.seq < 100;
    });
  });

  const RunResult replay = Mapctl(
      **server, {"replay", TrackingDir(), "--robot", "car1", "--map", "kitti", "--quiet", "--token", robot_token},
      dir.path());
  ASSERT_TRUE(replay.exit.ExitedWith(0)) << replay.stderr_text;
  EXPECT_NE((replay.stdout_text + replay.stderr_text).find("acked 100"), std::string::npos) << replay.stdout_text;
  ASSERT_EQ(WaitForMapVersion(*client, "kitti", 100, std::chrono::seconds(180)), 100u);

  // The pose: the provided pose of the last frame. The server publishes a frame's pose right
  // after the commit that raises the map version, so for a moment it may trail the version by
  // one frame (seen once in CI on a loaded machine: seq 99 at version 100).
  auto pose = client->GetPose("car1");
  for (const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(10);
       pose.ok() && pose->seq < 100u && std::chrono::steady_clock::now() < deadline;) {
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
    pose = client->GetPose("car1");
  }
  ASSERT_TRUE(pose.ok()) << pose.status().message();
  EXPECT_EQ(pose->seq, 100u);
  EXPECT_EQ(pose->source, PoseSource::kProvided);
  const Transform3d& truth = T_map_velo[static_cast<size_t>(seq->scan_frames.back())];
  EXPECT_LT((pose->T_map_sensor.translation() - truth.translation()).norm(), 1e-6);
  poses.join();  // ends at the pose of frame 100
  {
    std::lock_guard lock(poses_mutex);
    EXPECT_EQ(streamed_seqs.size(), 100u);
    EXPECT_EQ(*streamed_seqs.begin(), 1u);
    EXPECT_EQ(*streamed_seqs.rbegin(), 100u);
  }
  // The same over HTTP with a viewer token: the map's robots with their latest pose, the trajectory.
  {
    httplib::Client http("127.0.0.1", (*server)->http_port());
    const httplib::Headers viewer = {{"Authorization", std::string("Bearer ") + integration::kTestViewerToken}};
    auto robots = http.Get("/api/v1/maps/kitti/robots", viewer);
    ASSERT_TRUE(robots && robots->status == 200) << (robots ? robots->body : "no answer");
    const nlohmann::json listed = nlohmann::json::parse(robots->body);
    ASSERT_EQ(listed["robots"].size(), 1u);
    EXPECT_EQ(listed["robots"][0]["pose"]["seq"].get<uint64_t>(), 100u);
    EXPECT_NEAR(listed["robots"][0]["pose"]["x"].get<double>(), pose->T_map_base.translation().x(), 1e-6);
    auto trajectory = http.Get("/api/v1/robots/car1/trajectory?max_poses=1000", viewer);
    ASSERT_TRUE(trajectory && trajectory->status == 200);
    const nlohmann::json track = nlohmann::json::parse(trajectory->body);
    ASSERT_EQ(track["poses"].size(), 100u);
    EXPECT_EQ(track["poses"][0]["seq"].get<uint64_t>(), 1u);
  }

  // Cells of the labelled parked cars (points inside parked-track boxes, in the map frame).
  const auto tracks = readers::ClassifyTracks(seq->labels, seq->calib, T_map_velo, seq->timestamps_s);
  std::map<CellKey, std::array<int, 3>> labelled;
  Eigen::AlignedBox3d parked_box;
  for (const int frame : seq->scan_frames) {
    auto scan = seq->ReadScan(frame);
    ASSERT_TRUE(scan.ok());
    const auto labels = readers::LabelTrackingFrame(*scan, readers::LabelsOfFrame(seq->labels, frame), seq->calib, tracks);
    const Transform3d& T = T_map_velo[static_cast<size_t>(frame)];
    for (size_t i = 0; i < scan->size(); ++i) {
      if (!labels.in_camera_fov[i] || labels.ignore[i]) continue;
      const PointXYZI& p = scan->points_sensor[i];
      const Eigen::Vector3d w = T * Eigen::Vector3d(p.x, p.y, p.z);
      ++labelled[CellOf(w, 0.2)][static_cast<size_t>(labels.type[i])];
      if (labels.type[i] == DynamicType::kMovable) parked_box.extend(w);
    }
  }
  RegionQuery q;
  q.map_id = "kitti";
  q.box_map = {parked_box.min().x(), parked_box.min().y(), parked_box.min().z(),
               parked_box.max().x(), parked_box.max().y(), parked_box.max().z()};
  q.min_reflectance = 0.5f;
  auto region = client->GetWholeRegion(q);
  ASSERT_TRUE(region.ok()) << region.status().message();
  size_t parked = 0, parked_movable = 0;
  for (const PackedCell& c : region->cells) {
    const CellKey k = CellOf(Eigen::Vector3d(static_cast<double>(c.center_x_m), static_cast<double>(c.center_y_m), static_cast<double>(c.center_z_m)), 0.2);
    auto it = labelled.find(k);
    if (it == labelled.end()) continue;
    const auto& h = it->second;
    const int total = h[0] + h[1] + h[2];
    if (h[1] < 3 || h[1] < 0.8 * total) continue;
    ++parked;
    parked_movable += c.p_movable > c.p_static && c.p_movable > c.p_moving;
  }
  ASSERT_GT(parked, 200u);
  const double movable_share = static_cast<double>(parked_movable) / static_cast<double>(parked);
  std::printf("region: %zu occupied parked-car cells, %.3f most likely movable\n", parked, movable_share);
  EXPECT_GT(movable_share, 0.7);

  // The costmap over the parked cars shows them: occupied columns whose dominant type is movable.
  CostmapQuery cq;
  cq.map_id = "kitti";
  cq.min_x_m = parked_box.min().x();
  cq.min_y_m = parked_box.min().y();
  cq.max_x_m = parked_box.max().x();
  cq.max_y_m = parked_box.max().y();
  cq.z_min_m = parked_box.min().z();
  cq.z_max_m = parked_box.max().z();
  cq.resolution_m = 0.2;
  auto costmap = client->GetCostmap(cq);
  ASSERT_TRUE(costmap.ok()) << costmap.status().message();
  size_t movable_columns = 0;
  for (size_t i = 0; i < costmap->occupancy.size(); ++i) {
    if (costmap->occupancy[i] != kCostmapUnknown && costmap->occupancy[i] >= 50 && costmap->dominant_type[i] == 2) {
      ++movable_columns;
    }
  }
  EXPECT_GT(movable_columns, 50u);

  // The change stream delivered every block the map holds now.
  RegionQuery all = q;
  all.box_map = {-200, -200, -20, 200, 200, 20};
  all.min_reflectance = 0.f;
  all.max_cells = 0;
  all.lod = 3;  // 8^3 cells per returned cell: one per block
  auto blocks = client->GetWholeRegion(all);
  ASSERT_TRUE(blocks.ok()) << blocks.status().message();
  std::this_thread::sleep_for(std::chrono::seconds(1));
  stop = true;
  {
    std::lock_guard lock(changes_mutex);
    size_t missing = 0;
    for (const PackedCell& c : blocks->cells) {
      const double block_m = 0.2 * 8;
      const std::tuple<int32_t, int32_t, int32_t> b{static_cast<int32_t>(std::floor(static_cast<double>(c.center_x_m) / block_m)),
                                                    static_cast<int32_t>(std::floor(static_cast<double>(c.center_y_m) / block_m)),
                                                    static_cast<int32_t>(std::floor(static_cast<double>(c.center_z_m) / block_m))};
      missing += changed_blocks.count(b) == 0;
    }
    EXPECT_GT(blocks->cells.size(), 1000u);
    EXPECT_EQ(missing, 0u) << "of " << blocks->cells.size() << " blocks";
  }
  // Ends the change stream (the server closes streams at shutdown).
  ASSERT_TRUE((*server)->Stop().ok());
  changes.join();
}

// The map of a replay into `server` until it holds `scans`: every cell of the area the frames
// cover, page by page.
std::vector<PackedCell> WholeMap(const ServerProcess& server, int scans) {
  auto client = MapClient::Connect(server.grpc_target(), integration::WithToken(integration::kTestAdminToken));
  EXPECT_TRUE(client.ok());
  if (!client.ok()) return {};
  EXPECT_EQ(WaitForMapVersion(*client, "kitti", static_cast<uint64_t>(scans), std::chrono::seconds(180)),
            static_cast<uint64_t>(scans));
  RegionQuery q;
  q.map_id = "kitti";
  q.box_map = {-1e4, -1e4, -1e3, 1e4, 1e4, 1e3};
  q.min_reflectance = 0.f;
  auto region = client->GetWholeRegion(q);
  EXPECT_TRUE(region.ok()) << region.status().message();
  EXPECT_EQ(region.ok() ? region->map_version : 0u, static_cast<uint64_t>(scans));
  return region.ok() ? region->cells : std::vector<PackedCell>{};
}

// Exactly once and exact with the default estimator (the CNN, whose motion prior remembers
// earlier scans): a server SIGKILLed 20 times during `mapctl replay --resume` ends with the map
// of a clean replay of the same frames into another server, cell by cell and bit for bit. That
// takes each robot's pipeline state (estimator history, pose tracker) stored with the map's
// counters and restored before the log is replayed; without it 5 % of the cells differed (the
// outside probe's 34,248 of 645,556). pipeline.workers 1: integration on one thread both times
// (two threads sum floats in another order).
TEST(IngestIntegrationTest, KilledServerRecoversEveryAcknowledgedFrameExactlyOnce) {
  constexpr int kScans = 100;
  const int kKills = std::getenv("MAPSERVER_CRASH_KILLS") ? std::atoi(std::getenv("MAPSERVER_CRASH_KILLS")) : 20;
  const testdata::TempDir dir;
  const auto config_of = [](const std::string& data_dir) {
    return TestServerConfig(data_dir, R"("pipeline": {"workers": 1}, "storage": {"flush_interval_s": 0.3})");
  };
  std::mt19937 rng(20261215);
  std::uniform_int_distribution<int> delay_ms(300, 1500);
  auto seq = readers::OpenKittiTrackingSequence(TrackingDir());
  ASSERT_TRUE(seq.ok());
  const auto create = [&](const std::string& data_dir) {
    auto server = ServerProcess::Start(dir.path(), config_of(data_dir));
    ASSERT_TRUE(server.ok()) << server.status().message();
    ASSERT_TRUE(Mapctl(**server, {"maps", "create", "kitti", "--origin", OriginArg(*seq)}, dir.path()).exit.ExitedWith(0));
    ASSERT_TRUE(Mapctl(**server, {"robots", "register", "car1", "--map", "kitti"}, dir.path()).exit.ExitedWith(0));
    ASSERT_TRUE((*server)->Stop().ok());
  };
  ASSERT_NO_FATAL_FAILURE(create(dir.File("var")));
  const std::vector<std::string> replay_args{"replay", TrackingDir(), "--robot", "car1", "--map", "kitti",
                                             "--count", std::to_string(kScans), "--resume", "--quiet",
                                             "--max-reconnects", "0",
                                             // Half real time (5 Hz): the 100 frames span more than the
                                             // kills' total run time on any machine.
                                             "--rate", "0.5"};
  int kills_during_replay = 0;
  for (int k = 0; k < kKills; ++k) {
    auto server = ServerProcess::Start(dir.path(), config_of(dir.File("var")));
    ASSERT_TRUE(server.ok()) << "restart " << k << ": " << server.status().message();
    std::vector<std::string> args = replay_args;
    args.push_back("--server");
    args.push_back((*server)->grpc_target());
    args.push_back("--token");
    args.push_back(integration::kTestAdminToken);
    auto replay = integration::ChildProcess::Start(BinPath("mapctl"), args, dir.File("replay.err"));
    ASSERT_TRUE(replay.ok());
    std::this_thread::sleep_for(std::chrono::milliseconds(delay_ms(rng)));
    const bool still_replaying = !(*replay)->Wait(std::chrono::milliseconds(1)).ok();
    kills_during_replay += still_replaying;
    (*server)->process().Kill();  // SIGKILL: no flush, no clean shutdown
    (void)(*replay)->Wait(std::chrono::seconds(20));
  }
  std::printf("crash test: %d of %d kills hit a running replay\n", kills_during_replay, kKills);
  EXPECT_GE(kills_during_replay, kKills * 3 / 4);

  auto server = ServerProcess::Start(dir.path(), config_of(dir.File("var")));
  ASSERT_TRUE(server.ok()) << server.status().message();
  // The latest pose is back before any new frame (it is stored with the map).
  auto client = MapClient::Connect((*server)->grpc_target(), integration::WithToken(integration::kTestAdminToken));
  ASSERT_TRUE(client.ok());
  auto pose_after_restart = client->GetPose("car1");
  EXPECT_TRUE(pose_after_restart.ok()) << pose_after_restart.status().message();
  const RunResult last = Mapctl(**server, {"replay", TrackingDir(), "--robot", "car1", "--map", "kitti", "--count",
                                           std::to_string(kScans), "--resume", "--quiet"},
                                dir.path());
  ASSERT_TRUE(last.exit.ExitedWith(0)) << last.stderr_text;
  // Exactly once: the map's version counts commits, one per integrated frame.
  const std::vector<PackedCell> recovered = WholeMap(**server, kScans);
  ASSERT_TRUE((*server)->Stop().ok());

  // The reference: the same frames, replayed once into a server that is never killed.
  ASSERT_NO_FATAL_FAILURE(create(dir.File("clean")));
  auto clean = ServerProcess::Start(dir.path(), config_of(dir.File("clean")));
  ASSERT_TRUE(clean.ok()) << clean.status().message();
  const RunResult reference_replay = Mapctl(**clean, {"replay", TrackingDir(), "--robot", "car1", "--map", "kitti",
                                                      "--count", std::to_string(kScans), "--quiet"},
                                            dir.path());
  ASSERT_TRUE(reference_replay.exit.ExitedWith(0)) << reference_replay.stderr_text;
  const std::vector<PackedCell> reference = WholeMap(**clean, kScans);
  ASSERT_TRUE((*clean)->Stop().ok());

  ASSERT_GT(reference.size(), 500000u);
  ASSERT_EQ(recovered.size(), reference.size());
  size_t differing = 0;
  for (size_t i = 0; i < reference.size(); ++i) differing += !(recovered[i] == reference[i]);
  std::printf("crash test: %zu of %zu cells differ from the clean replay (default estimator)\n", differing,
              reference.size());
  EXPECT_EQ(differing, 0u) << "of " << reference.size() << " cells";
}

// A robot without poses is registered against the map it builds, while its earlier frames are
// still being integrated (the next frame is prepared beside the commit): the same frame can
// register a little differently a moment later. The map's answers of each frame's pose are kept
// beside it in the scan log, so a server SIGKILLed before any flush replays every frame with the
// pose it had: the map after the restart equals the map before the kill, cell by cell and bit
// for bit, and so does the last pose. pipeline.workers 1: integration on one thread both times.
TEST(IngestIntegrationTest, KilledServerReplaysTheRegisteredPosesOfItsFrames) {
  constexpr int kScans = 40;
  const testdata::TempDir dir;
  // No flush before the kill: the restart replays the whole log.
  const std::string config =
      TestServerConfig(dir.File("var"), R"("pipeline": {"workers": 1}, "storage": {"flush_interval_s": 3600})");
  auto seq = readers::OpenKittiTrackingSequence(TrackingDir());
  ASSERT_TRUE(seq.ok());
  auto server = ServerProcess::Start(dir.path(), config);
  ASSERT_TRUE(server.ok()) << server.status().message();
  ASSERT_TRUE(Mapctl(**server, {"maps", "create", "kitti"}, dir.path()).exit.ExitedWith(0));
  ASSERT_TRUE(Mapctl(**server, {"robots", "register", "car1", "--map", "kitti"}, dir.path()).exit.ExitedWith(0));
  const RunResult replay = Mapctl(**server, {"replay", TrackingDir(), "--robot", "car1", "--map", "kitti", "--poses",
                                             "odometry", "--count", std::to_string(kScans), "--rate", "0", "--quiet"},
                                  dir.path());
  ASSERT_TRUE(replay.exit.ExitedWith(0)) << replay.stderr_text;
  const std::vector<PackedCell> before = WholeMap(**server, kScans);
  auto client = MapClient::Connect((*server)->grpc_target(), integration::WithToken(integration::kTestAdminToken));
  ASSERT_TRUE(client.ok());
  auto pose_before = client->GetPose("car1");
  ASSERT_TRUE(pose_before.ok()) << pose_before.status().message();
  EXPECT_EQ(pose_before->source, client::PoseSource::kRegistered);
  EXPECT_EQ(pose_before->seq, static_cast<uint64_t>(kScans));
  (*server)->process().Kill();  // SIGKILL: nothing flushed

  auto restarted = ServerProcess::Start(dir.path(), config);
  ASSERT_TRUE(restarted.ok()) << restarted.status().message();
  const std::vector<PackedCell> after = WholeMap(**restarted, kScans);
  auto client_after = MapClient::Connect((*restarted)->grpc_target(), integration::WithToken(integration::kTestAdminToken));
  ASSERT_TRUE(client_after.ok());
  auto pose_after = client_after->GetPose("car1");
  ASSERT_TRUE(pose_after.ok()) << pose_after.status().message();
  ASSERT_TRUE((*restarted)->Stop().ok());

  ASSERT_GT(before.size(), 100000u);
  ASSERT_EQ(after.size(), before.size());
  size_t differing = 0;
  for (size_t i = 0; i < before.size(); ++i) differing += !(after[i] == before[i]);
  std::printf("registered-pose recovery: %zu of %zu cells differ after the restart\n", differing, before.size());
  EXPECT_EQ(differing, 0u) << "of " << before.size() << " cells";
  EXPECT_EQ(pose_after->seq, pose_before->seq);
  EXPECT_EQ(pose_after->source, client::PoseSource::kRegistered);
  EXPECT_TRUE(pose_after->T_map_sensor.matrix() == pose_before->T_map_sensor.matrix());
}

}  // namespace
}  // namespace mapserver
