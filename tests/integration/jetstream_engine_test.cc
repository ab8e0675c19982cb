// storage.engine "jetstream" with the real binaries: a mapserver on a real nats-server builds a
// map from real frames; a second mapserver, with a data folder of its own, started on the same
// JetStream after the first stopped, serves the same cells, knows the robot and its token, and
// continues the robot's session where it stopped.
#include <gtest/gtest.h>

#include <chrono>
#include <filesystem>
#include <string>

#include <thread>

#include "client/map_client.h"
#include "tests/integration/region_util.h"
#include "tests/integration/server_process.h"
#include "tests/testdata/nats_server.h"
#include "tests/testdata/testdata.h"

#include <httplib.h>

namespace mapserver {
namespace {

using namespace ::mapserver::client;  // the client library these tests drive
using integration::BinPath;
using integration::RunProcess;
using integration::ServerProcess;
using integration::WaitForMapVersion;

constexpr char kMapId[] = "js-street";

std::string JetStreamConfig(const std::string& data_dir, const std::string& url) {
  return integration::TestServerConfig(
      data_dir, R"("storage": {"engine": "jetstream", "jetstream_url": ")" + url +
                    R"(", "flush_interval_s": 0.5}, "dynamics": {"estimator": "all-static"})");
}

Region MustRegion(const MapClient& client) { return integration::CellsAround(client, kMapId, 30); }

TEST(JetStreamEngineTest, ASecondServerOnTheSameJetStreamServesTheMapAndContinuesTheRobot) {
  const testdata::TempDir dir;
  std::filesystem::create_directories(dir.File("a"));
  std::filesystem::create_directories(dir.File("b"));
  auto nats = testdata::NatsServer::Start(dir.File("nats"));
  ASSERT_TRUE(nats.ok()) << nats.status().ToString();
  const std::string tracking_dir = testdata::DataPath("kitti-tracking-0000");
  const auto replay = [&](const ServerProcess& server, const std::string& token, int count) {
    auto run = RunProcess(BinPath("mapctl"),
                          {"replay", tracking_dir, "--robot", "car1", "--map", kMapId, "--count", std::to_string(count),
                           "--resume", "--quiet", "--server", server.grpc_target(), "--token", token},
                          dir.path(), std::chrono::minutes(2));
    ASSERT_TRUE(run.ok()) << run.status().ToString();
    ASSERT_TRUE(run->exit.ExitedWith(0)) << run->stdout_text << run->stderr_text;
  };

  std::string robot_token;
  Region first;
  {
    auto a = ServerProcess::Start(dir.File("a"), JetStreamConfig(dir.File("a/var"), (*nats)->url()));
    ASSERT_TRUE(a.ok()) << a.status().ToString();
    auto admin = MapClient::Connect((*a)->grpc_target(), integration::WithToken(integration::kTestAdminToken));
    ASSERT_TRUE(admin.ok());
    MapSpec spec;
    spec.map_id = kMapId;  // its origin: the first GNSS fix the robot sends
    ASSERT_TRUE(admin->CreateMap(spec).ok());
    auto token = admin->RegisterRobot("car1", kMapId, RobotRole::kMapper);
    ASSERT_TRUE(token.ok()) << token.status().ToString();
    robot_token = *token;
    replay(**a, robot_token, 8);
    ASSERT_EQ(WaitForMapVersion(*admin, kMapId, 8, std::chrono::seconds(60)), 8u);
    first = MustRegion(*admin);
    ASSERT_GT(first.cells.size(), 1000u);
    auto stopped = (*a)->Stop();
    ASSERT_TRUE(stopped.ok() && stopped->ExitedWith(0)) << (stopped.ok() ? stopped->ToString() : stopped.status().ToString());
  }

  auto b = ServerProcess::Start(dir.File("b"), JetStreamConfig(dir.File("b/var"), (*nats)->url()));
  ASSERT_TRUE(b.ok()) << b.status().ToString();
  auto viewer = MapClient::Connect((*b)->grpc_target(), integration::WithToken(integration::kTestViewerToken));
  ASSERT_TRUE(viewer.ok());
  const Region again = MustRegion(*viewer);
  EXPECT_EQ(again.map_version, first.map_version);
  EXPECT_EQ(again.cells.size(), first.cells.size());
  EXPECT_TRUE(again.cells == first.cells) << "the cells differ";
  // The robot's token, registered on the first server, works on this one, and --resume sends
  // only the frames after those the first one acknowledged.
  replay(**b, robot_token, 12);
  EXPECT_EQ(WaitForMapVersion(*viewer, kMapId, 12, std::chrono::seconds(60)), 12u);
}

// /readyz follows the JetStream deployment: 503 naming it while the nats-server is down, ready
// again once it is back (the client reconnects by itself).
TEST(JetStreamEngineTest, ReadyzIsFalseWhileJetStreamIsUnreachable) {
  const testdata::TempDir dir;
  std::filesystem::create_directories(dir.File("a"));
  auto nats = testdata::NatsServer::Start(dir.File("nats"));
  ASSERT_TRUE(nats.ok()) << nats.status().ToString();
  const int nats_port = (*nats)->port();
  auto server = ServerProcess::Start(dir.File("a"), JetStreamConfig(dir.File("a/var"), (*nats)->url()));
  ASSERT_TRUE(server.ok()) << server.status().ToString();
  httplib::Client http("127.0.0.1", (*server)->http_port());
  const auto readyz_until = [&](int status, std::chrono::seconds timeout) -> std::string {
    const auto deadline = std::chrono::steady_clock::now() + timeout;
    std::string body = "(no answer)";
    while (std::chrono::steady_clock::now() < deadline) {
      if (auto r = http.Get("/readyz"); r) {
        body = r->body;
        if (r->status == status) return body;
      }
      std::this_thread::sleep_for(std::chrono::milliseconds(200));
    }
    ADD_FAILURE() << "/readyz did not answer " << status << " within " << timeout.count() << " s; last: " << body;
    return body;
  };
  EXPECT_EQ(readyz_until(200, std::chrono::seconds(10)).rfind("ready", 0), 0u);
  nats->reset();  // the nats-server stops
  const std::string down = readyz_until(503, std::chrono::seconds(15));
  EXPECT_NE(down.find("storage unreachable"), std::string::npos) << down;
  auto back = testdata::NatsServer::Start(dir.File("nats"), nats_port);
  ASSERT_TRUE(back.ok()) << back.status().ToString();
  readyz_until(200, std::chrono::seconds(30));
}

}  // namespace
}  // namespace mapserver
