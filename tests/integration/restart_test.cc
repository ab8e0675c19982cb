// A robot's upload outlasts a server restart: `mapctl replay` of real kitti-tracking-0000 frames
// while the server is killed (SIGKILL, no clean shutdown) and started again ~7 s later on the
// same ports and data dir (longer than one restart, 5.5-6.7 s measured). The replay reconnects
// with its backoff (no option given: the default --reconnect-for) and finishes; every frame is
// acknowledged, durable once and integrated once.
#include <gtest/gtest.h>

#include <chrono>
#include <cstdio>
#include <regex>
#include <string>
#include <thread>
#include <vector>

#include "client/map_client.h"
#include "readers/kitti_tracking.h"
#include "tests/integration/server_process.h"
#include "tests/testdata/testdata.h"

namespace mapserver::integration {
namespace {

using namespace ::mapserver::client;  // the client library these tests drive

using Clock = std::chrono::steady_clock;

// The robot's last durable seq on the server (0 when unknown or unreachable).
uint64_t LastDurableSeq(const MapClient& admin, const std::string& robot_id) {
  auto robots = admin.ListRobots("kitti");
  if (!robots.ok()) return 0;
  for (const RobotInfo& robot : *robots) {
    if (robot.robot_id == robot_id) return robot.last_durable_seq;
  }
  return 0;
}

uint64_t MapVersion(const MapClient& client) {
  RegionQuery q;
  q.map_id = "kitti";
  q.box_map = {0, 0, 0, 0.1, 0.1, 0.1};
  auto region = client.GetRegion(q);
  return region.ok() ? region->map_version : 0;
}

TEST(RestartIntegrationTest, ReplayOutlastsAServerKilledAndRestartedSevenSecondsLater) {
  constexpr int kFrames = 40;
  constexpr std::chrono::milliseconds kDown{7000};
  const std::string root = testdata::DataPath("kitti-tracking-0000");
  auto sequence = readers::OpenKittiTrackingSequence(root);
  ASSERT_TRUE(sequence.ok()) << sequence.status().ToString();
  const testdata::TempDir dir;
  const std::string config =
      TestServerConfig(dir.File("var"), R"("dynamics": {"estimator": "all-static"})");
  auto server = ServerProcess::Start(dir.path(), config);
  ASSERT_TRUE(server.ok()) << server.status().message();
  const int grpc_port = (*server)->grpc_port();
  const int http_port = (*server)->http_port();
  const std::string target = (*server)->grpc_target();
  auto admin = MapClient::Connect(target, WithToken(kTestAdminToken));
  ASSERT_TRUE(admin.ok());
  const readers::OxtsRecord& origin = sequence->oxts[static_cast<size_t>(sequence->scan_frames[0])];
  MapSpec spec;
  spec.map_id = "kitti";
  spec.origin = Geodetic{origin.lat_deg, origin.lon_deg, origin.alt_m};
  ASSERT_TRUE(admin->CreateMap(spec).ok());
  auto token = admin->RegisterRobot("car1", "kitti", RobotRole::kMapper);
  ASSERT_TRUE(token.ok()) << token.status().ToString();

  // At the recorded rate (10 Hz) the 40 frames take 4 s, so the kill lands in the middle.
  auto replay = ChildProcess::Start(
      BinPath("mapctl"),
      {"replay", root, "--robot", "car1", "--map", "kitti", "--count", std::to_string(kFrames),
       "--rate", "1", "--window", "4", "--quiet", "--server", target, "--token", *token},
      dir.File("replay.err"));
  ASSERT_TRUE(replay.ok()) << replay.status().ToString();
  const Clock::time_point wait_until = Clock::now() + std::chrono::seconds(60);
  uint64_t durable_at_kill = 0;
  while (Clock::now() < wait_until && (durable_at_kill = LastDurableSeq(*admin, "car1")) < 8) {
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  ASSERT_GE(durable_at_kill, 8u) << (*replay)->Stderr();
  (*server)->process().Kill();  // SIGKILL: no flush, no clean shutdown
  const Clock::time_point killed_at = Clock::now();
  ASSERT_FALSE((*replay)->Wait(std::chrono::milliseconds(1)).ok()) << "the replay ended with the server";

  std::this_thread::sleep_until(killed_at + kDown);
  // The replay is still waiting for the server rather than giving up.
  ASSERT_FALSE((*replay)->Wait(std::chrono::milliseconds(1)).ok()) << (*replay)->Stderr();
  auto restarted = ServerProcess::Start(
      dir.path(), config,
      {"--grpc-port", std::to_string(grpc_port), "--http-port", std::to_string(http_port)});
  ASSERT_TRUE(restarted.ok()) << restarted.status().message();
  const double restart_s = std::chrono::duration<double>(Clock::now() - killed_at).count();

  auto exit = (*replay)->Wait(std::chrono::minutes(3));
  ASSERT_TRUE(exit.ok()) << exit.status().ToString();
  auto output = (*replay)->ReadAll(std::chrono::seconds(5));
  ASSERT_TRUE(output.ok()) << output.status().ToString();
  const double done_s = std::chrono::duration<double>(Clock::now() - killed_at).count();
  ASSERT_TRUE(exit->ExitedWith(0)) << exit->ToString() << "\n" << (*replay)->Stderr();
  std::printf("restart test: killed with %llu of %d frames durable, listening again %.1f s "
              "later, replay done %.1f s after the kill: %s",
              static_cast<unsigned long long>(durable_at_kill), kFrames, restart_s, done_s,
              output->c_str());
  std::smatch m;
  const std::regex summary(
      R"(frames (\d+) acked (\d+) skipped (\d+) duplicate (\d+) rejected (\d+) reconnects (\d+))");
  ASSERT_TRUE(std::regex_search(*output, m, summary)) << *output;
  EXPECT_EQ(std::stoi(m[1].str()), kFrames);
  EXPECT_EQ(std::stoi(m[2].str()), kFrames);
  EXPECT_EQ(std::stoi(m[4].str()), 0);  // no durable frame came back as a duplicate
  EXPECT_EQ(std::stoi(m[5].str()), 0);
  EXPECT_GE(std::stoi(m[6].str()), 1);

  auto after = MapClient::Connect((*restarted)->grpc_target(), WithToken(kTestAdminToken));
  ASSERT_TRUE(after.ok());
  EXPECT_EQ(LastDurableSeq(*after, "car1"), static_cast<uint64_t>(kFrames));
  // The map's version counts integrated scans: every frame once, none twice (recovery replayed
  // the frames that were durable at the kill, the rest came after the reconnect).
  const Clock::time_point deadline = Clock::now() + std::chrono::seconds(60);
  uint64_t version = MapVersion(*after);
  while (version < static_cast<uint64_t>(kFrames) && Clock::now() < deadline) {
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
    version = MapVersion(*after);
  }
  std::this_thread::sleep_for(std::chrono::milliseconds(500));
  EXPECT_EQ(MapVersion(*after), static_cast<uint64_t>(kFrames));
  ASSERT_TRUE((*restarted)->Stop().ok());
}

}  // namespace
}  // namespace mapserver::integration
