// Cluster mode with the real binaries: two mapservers, each with a data folder of its own, on
// one real nats-server (storage.engine jetstream), robots replaying the real kitti-tracking-0000
// frames into one map through either node. One node writes the map (its lease), the other
// appends its robot's frames and answers from the store; when the writer is killed, the other
// takes the map over and continues it exactly as one node would have built it.
#include <gtest/gtest.h>

#include <chrono>
#include <csignal>
#include <filesystem>
#include <functional>
#include <string>
#include <thread>
#include <vector>

#include "client/map_client.h"
#include "tests/integration/region_util.h"
#include "tests/integration/server_process.h"
#include "tests/testdata/nats_server.h"
#include "tests/testdata/testdata.h"

#include <httplib.h>  // after the project's headers (Eigen)

namespace mapserver {
namespace {

using namespace ::mapserver::client;  // the client library these tests drive
using integration::BinPath;
using integration::RunProcess;
using integration::ServerProcess;
using integration::WaitForMapVersion;

constexpr char kMapId[] = "cluster-street";

// `refresh_s`: storage.cluster_refresh_interval_s.
std::string NodeConfig(const std::string& data_dir, const std::string& url, const std::string& node_id,
                       int replicas, double refresh_s = 1.0) {
  return integration::TestServerConfig(
      data_dir, R"("storage": {"engine": "jetstream", "jetstream_url": ")" + url +
                    R"(", "jetstream_replicas": )" + std::to_string(replicas) +
                    R"(, "flush_interval_s": 0.5, "jetstream_lease_ttl_s": 3, "cluster_refresh_interval_s": )" +
                    std::to_string(refresh_s) + R"(, "node_id": ")" + node_id +
                    R"("}, "dynamics": {"estimator": "all-static"})");
}

std::string RocksConfig(const std::string& data_dir) {
  return integration::TestServerConfig(data_dir, R"("dynamics": {"estimator": "all-static"})");
}

MapClient Admin(const ServerProcess& server) { return integration::AdminOf(server); }

Region RegionOf(const MapClient& client) { return integration::CellsAround(client, kMapId, 40); }

// The map as `client`'s node answers it once it reflects `scans` scans (a reader's copy follows
// the store within a second or two of the writer's flush).
Region RegionAt(const MapClient& client, uint64_t scans) {
  EXPECT_EQ(WaitForMapVersion(client, kMapId, scans, std::chrono::seconds(60)), scans);
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(30);
  Region region = RegionOf(client);
  while (region.map_version < scans && std::chrono::steady_clock::now() < deadline) {
    std::this_thread::sleep_for(std::chrono::milliseconds(200));
    region = RegionOf(client);
  }
  return region;
}

// The value of the /metrics sample `sample` (name with its labels) once `accept` takes it, within
// 15 s (the cluster figures follow the claims, every second); the last value read otherwise, or
// -1 if the sample never appeared.
double MetricWhen(const ServerProcess& node, const std::string& sample, const std::function<bool(double)>& accept) {
  httplib::Client http("127.0.0.1", node.http_port());
  http.set_read_timeout(10, 0);
  double value = -1;
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(15);
  while (std::chrono::steady_clock::now() < deadline) {
    auto result = http.Get("/metrics", {{"Authorization", std::string("Bearer ") + integration::kTestAdminToken}});
    if (result && result->status == 200) {
      const size_t at = result->body.find("\n" + sample + " ");
      if (at != std::string::npos) {
        value = std::stod(result->body.substr(at + sample.size() + 2));
        if (accept(value)) return value;
      }
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(300));
  }
  return value;
}

class ClusterTest : public ::testing::Test {
 protected:
  // One nats-server (the default), or a cluster of three with 3 replicas.
  void StartNats(int servers) {
    if (servers == 1) {
      auto one = testdata::NatsServer::Start(dir_.File("nats"));
      ASSERT_TRUE(one.ok()) << one.status().ToString();
      nats_.push_back(std::move(*one));
    } else {
      auto cluster = testdata::NatsServer::StartCluster(dir_.File("nats"), servers);
      ASSERT_TRUE(cluster.ok()) << cluster.status().ToString();
      nats_ = std::move(*cluster);
    }
    replicas_ = servers;
  }

  std::unique_ptr<ServerProcess> StartNode(const std::string& name, double refresh_s = 1.0) {
    if (nats_.empty()) StartNats(1);
    std::filesystem::create_directories(dir_.File(name));
    auto node = ServerProcess::Start(dir_.File(name), NodeConfig(dir_.File(name + "/var"), testdata::NatsServer::UrlsOf(nats_),
                                                                 name, replicas_, refresh_s));
    EXPECT_TRUE(node.ok()) << node.status().ToString();
    return node.ok() ? std::move(*node) : nullptr;
  }

  // Creates the map and registers car1 and car2 on `node`; returns their tokens.
  std::pair<std::string, std::string> CreateMapAndRobots(const ServerProcess& node) {
    MapClient admin = Admin(node);
    MapSpec spec;
    spec.map_id = kMapId;  // its origin: the first GNSS fix a robot sends
    EXPECT_TRUE(admin.CreateMap(spec).ok());
    auto car1 = admin.RegisterRobot("car1", kMapId, RobotRole::kMapper);
    auto car2 = admin.RegisterRobot("car2", kMapId, RobotRole::kMapper);
    EXPECT_TRUE(car1.ok() && car2.ok());
    return {car1.ok() ? *car1 : "", car2.ok() ? *car2 : ""};
  }

  // mapctl replay of the first `count` real frames as `robot` at their recorded 10 Hz (resuming after the
  // acknowledged ones; two robots at once interleave in the log); a robot registered on another node is known here within a claim period (1 s), so a
  // refused session is tried again.
  void Replay(const ServerProcess& node, const std::string& robot, const std::string& token, int count) {
    const std::string tracking_dir = testdata::DataPath("kitti-tracking-0000");
    std::string output;
    for (int attempt = 0; attempt < 10; ++attempt) {
      auto run = RunProcess(BinPath("mapctl"),
                            {"replay", tracking_dir, "--robot", robot, "--map", kMapId, "--count", std::to_string(count),
                             "--resume", "--quiet", "--rate", "1", "--server", node.grpc_target(), "--token", token},
                            dir_.path(), std::chrono::minutes(2));
      ASSERT_TRUE(run.ok()) << run.status().ToString();
      if (run->exit.ExitedWith(0)) return;
      output = run->stdout_text + run->stderr_text;
      std::this_thread::sleep_for(std::chrono::milliseconds(500));
    }
    FAIL() << "mapctl replay as " << robot << " failed: " << output;
  }

  // The same frames, in the same log order, into one node on RocksDB: the reference map.
  Region SingleNodeReference(const std::vector<std::pair<std::string, int>>& replays) {
    std::filesystem::create_directories(dir_.File("reference"));
    auto node = ServerProcess::Start(dir_.File("reference"), RocksConfig(dir_.File("reference/var")));
    EXPECT_TRUE(node.ok()) << node.status().ToString();
    if (!node.ok()) return {};
    auto [car1, car2] = CreateMapAndRobots(**node);
    uint64_t scans = 0;
    for (const auto& [robot, count] : replays) {
      Replay(**node, robot, robot == "car1" ? car1 : car2, count);
      scans += static_cast<uint64_t>(count);
      EXPECT_EQ(WaitForMapVersion(Admin(**node), kMapId, scans, std::chrono::seconds(60)), scans);
    }
    return RegionOf(Admin(**node));
  }

  // The takeover test's body, on `nats_servers` servers.
  void TakeOverWhenTheWriterIsKilled(int nats_servers);

  testdata::TempDir dir_;
  std::vector<std::unique_ptr<testdata::NatsServer>> nats_;
  int replicas_ = 1;
};

TEST_F(ClusterTest, RobotsOnEitherNodeFeedOneMapThatBothNodesAnswer) {
  auto a = StartNode("a");
  auto b = StartNode("b");
  ASSERT_TRUE(a && b);
  auto [car1, car2] = CreateMapAndRobots(*a);  // a creates the map: it writes it
  Replay(*a, "car1", car1, 6);
  ASSERT_EQ(WaitForMapVersion(Admin(*a), kMapId, 6, std::chrono::seconds(60)), 6u);
  Replay(*b, "car2", car2, 2);  // once b knows the robots registered on a
  ASSERT_EQ(WaitForMapVersion(Admin(*a), kMapId, 8, std::chrono::seconds(60)), 8u);
  // Both robots at once, one through each node: b only appends car2's frames; a integrates
  // them from the shared log between its own.
  std::thread through_b([&] { Replay(*b, "car2", car2, 10); });
  Replay(*a, "car1", car1, 12);
  through_b.join();
  const Region on_a = RegionAt(Admin(*a), 22);  // every acknowledged frame, integrated once
  const Region on_b = RegionAt(Admin(*b), 22);
  EXPECT_EQ(on_a.map_version, 22u);
  EXPECT_EQ(on_b.map_version, on_a.map_version);
  ASSERT_GT(on_a.cells.size(), 1000u);
  EXPECT_EQ(on_b.cells.size(), on_a.cells.size());
  EXPECT_TRUE(on_b.cells == on_a.cells) << "node b answers other cells than the writer";
}

// storage.cluster_refresh_interval_s: a reader set to refresh every 10 min answers the map as it
// first read it while the writer goes on (no refresh after the first), and a reader at the
// default follows it.
TEST_F(ClusterTest, AReaderRefreshesItsCopyOnlyAsOftenAsConfigured) {
  auto a = StartNode("a");
  ASSERT_TRUE(a);
  auto [car1, car2] = CreateMapAndRobots(*a);
  Replay(*a, "car1", car1, 4);
  ASSERT_EQ(WaitForMapVersion(Admin(*a), kMapId, 4, std::chrono::seconds(60)), 4u);
  // The store holds all 4 scans before `slow` starts: `quick` reads them from it. (Started right
  // after `a` integrated them, `slow` could load the store before a's flush of the fourth on a
  // busy host, and then rightly keep version 3 for its 10 minutes.)
  auto quick = StartNode("quick");
  ASSERT_TRUE(quick);
  ASSERT_EQ(RegionAt(Admin(*quick), 4).map_version, 4u);
  auto slow = StartNode("slow", /*refresh_s=*/600);
  ASSERT_TRUE(slow);
  const Region first = RegionAt(Admin(*slow), 4);  // loaded at its start
  ASSERT_EQ(first.map_version, 4u);
  Replay(*a, "car1", car1, 8);
  EXPECT_EQ(RegionAt(Admin(*quick), 8).map_version, 8u);
  std::this_thread::sleep_for(std::chrono::seconds(3));  // three claims of `slow` since
  const Region later = RegionOf(Admin(*slow));
  EXPECT_EQ(later.map_version, 4u) << "the slow reader refreshed before its interval";
  EXPECT_TRUE(later.cells == first.cells);
}

TEST_F(ClusterTest, TheOtherNodeTakesTheMapOverWhenItsWriterIsKilled) { TakeOverWhenTheWriterIsKilled(1); }

// The same on a 3-server JetStream cluster with 3 replicas, where reads may come from a replica.
TEST_F(ClusterTest, TheOtherNodeTakesTheMapOverOnAThreeServerCluster) { TakeOverWhenTheWriterIsKilled(3); }

void ClusterTest::TakeOverWhenTheWriterIsKilled(int nats_servers) {
  StartNats(nats_servers);
  ASSERT_FALSE(HasFatalFailure());
  auto a = StartNode("a");
  auto b = StartNode("b");
  ASSERT_TRUE(a && b);
  auto [car1, car2] = CreateMapAndRobots(*a);
  Replay(*a, "car1", car1, 6);
  ASSERT_EQ(WaitForMapVersion(Admin(*a), kMapId, 6, std::chrono::seconds(60)), 6u);
  ASSERT_TRUE(a->process().Signal(SIGKILL).ok());  // the writer dies, flushed or not
  (void)a->process().Wait(std::chrono::seconds(10));
  // car2's frames through b are acknowledged at once (the log takes them); b integrates them
  // once a's lease expired, after replaying what a had not flushed.
  Replay(*b, "car2", car2, 10);
  const Region on_b = RegionAt(Admin(*b), 16);
  EXPECT_EQ(on_b.map_version, 16u);
  const auto equals = [](double expected) { return [expected](double v) { return v == expected; }; };
  const std::string map_label = std::string("{map=\"") + kMapId + "\"";
  EXPECT_EQ(MetricWhen(*b, "mapserver_cluster_lease_takeovers_total", equals(1)), 1);
  EXPECT_EQ(MetricWhen(*b, "mapserver_cluster_map_writer" + map_label + ",holder=\"b\"}", equals(1)), 1);
  EXPECT_EQ(MetricWhen(*b, "mapserver_cluster_log_lag_frames" + map_label + "}", equals(0)), 0);
  // b read from the log the frames logged while no node wrote the map (all of car2's where the
  // replay ended before a's lease expired), and what a had not flushed; not those it queued
  // itself after the takeover.
  EXPECT_GE(MetricWhen(*b, "mapserver_cluster_frames_read_from_log_total", [](double v) { return v >= 1; }), 1)
      << "b integrated car2's frames, and what a had not flushed, from the log";
  // a, restarted, is a reader now and answers what b wrote.
  a.reset();
  auto again = StartNode("a");
  ASSERT_TRUE(again);
  const Region on_a = RegionAt(Admin(*again), 16);
  EXPECT_EQ(on_a.map_version, 16u);
  EXPECT_TRUE(on_a.cells == on_b.cells) << "the restarted node answers other cells";
  EXPECT_EQ(MetricWhen(*again, "mapserver_cluster_map_writer" + map_label + ",holder=\"b\"}", equals(0)), 0);
  EXPECT_EQ(MetricWhen(*again, "mapserver_cluster_log_lag_frames" + map_label + "}", equals(0)), 0);
  EXPECT_GE(MetricWhen(*again, "mapserver_scan_log_bytes" + map_label + "}", [](double v) { return v >= 0; }), 0);
  // And the map is the one a single node builds from the same frames in the same order.
  const Region reference = SingleNodeReference({{"car1", 6}, {"car2", 10}});
  EXPECT_EQ(reference.map_version, 16u);
  ASSERT_GT(reference.cells.size(), 1000u);
  EXPECT_EQ(on_b.cells.size(), reference.cells.size());
  EXPECT_TRUE(on_b.cells == reference.cells) << "the taken-over map differs from a single node's";
}

}  // namespace
}  // namespace mapserver
