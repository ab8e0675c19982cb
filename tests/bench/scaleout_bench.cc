#include "tests/bench/scaleout_bench.h"

#include <sched.h>
#include <spdlog/spdlog.h>
#include <stdlib.h>

#include <algorithm>
#include <cerrno>
#include <chrono>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <iostream>
#include <map>
#include <memory>
#include <nlohmann/json.hpp>
#include <thread>
#include <vector>

#include "client/map_client.h"
#include "server/ingest_hub.h"
#include "tests/bench/bench_stats.h"
#include "tests/bench/cpu_time.h"
#include "tests/bench/robot_replay.h"
#include "tests/integration/server_process.h"
#include "tests/testdata/nats_server.h"
#include "tests/testdata/prometheus_text.h"

#include <httplib.h>

namespace mapserver::bench {
namespace {

using namespace ::mapserver::client;  // the client library the bench drives
using integration::ServerProcess;
using nlohmann::json;

constexpr char kAdminToken[] = "scaleout-bench-admin-token-0000";

// Every thread of process `pid` on CPU `cpu` only, as `taskset -a -p -c <cpu> <pid>`; threads
// started later inherit it from the thread that starts them.
Status PinProcess(pid_t pid, int cpu) {
  cpu_set_t set;
  CPU_ZERO(&set);
  CPU_SET(cpu, &set);
  std::error_code error;
  for (const auto& task : std::filesystem::directory_iterator("/proc/" + std::to_string(pid) + "/task", error)) {
    const pid_t tid = static_cast<pid_t>(std::stol(task.path().filename().string()));
    if (sched_setaffinity(tid, sizeof(set), &set) != 0 && errno != ESRCH) {
      return UnavailableError("cannot pin thread " + std::to_string(tid) + " to core " + std::to_string(cpu) + ": " +
                              std::strerror(errno));
    }
  }
  if (error) return UnavailableError("cannot list the threads of process " + std::to_string(pid) + ": " + error.message());
  return Status::Ok();
}

std::string NodeConfig(const ScaleOutBenchOptions& options, const std::string& data_dir, const std::string& url,
                       const std::string& node_id, int replicas) {
  const json config = {
      {"data_dir", data_dir},
      {"grpc", {{"listen_address", "127.0.0.1"}, {"port", 0}, {"shutdown_grace_s", 1.0}}},
      {"http", {{"listen_address", "127.0.0.1"}, {"port", 0}}},
      {"log", {{"level", "warn"}}},
      {"auth", {{"admin_token", kAdminToken}}},
      {"storage",
       {{"engine", "jetstream"},
        {"jetstream_url", url},
        {"jetstream_replicas", replicas},
        {"node_id", node_id},
        {"flush_interval_s", options.flush_interval_s},
        {"cluster_refresh_interval_s", options.refresh_interval_s}}},
      // One core per node: one estimate worker and one integration thread per map.
      {"pipeline", {{"workers", 1}, {"estimate_workers", 1}}},
      {"dynamics", {{"estimator", options.estimator}}},
  };
  return config.dump(2);
}

// The /metrics samples of a node.
std::map<std::string, double> MetricsOf(const ServerProcess& node) {
  httplib::Client http("127.0.0.1", node.http_port());
  auto response = http.Get("/metrics", {{"Authorization", std::string("Bearer ") + kAdminToken}});
  if (!response || response->status != 200) return {};
  return testdata::PrometheusSamples(response->body);
}

// Waits (10 s at most) until `node` (id `node_id`) says it writes `map_id`.
Status WaitUntilWriter(const ServerProcess& node, const std::string& node_id, const std::string& map_id) {
  const std::string sample = "mapserver_cluster_map_writer{map=\"" + map_id + "\",holder=\"" + node_id + "\"}";
  const auto deadline = BenchClock::now() + std::chrono::seconds(10);
  while (BenchClock::now() < deadline) {
    const auto samples = MetricsOf(node);
    if (auto it = samples.find(sample); it != samples.end() && it->second == 1) return Status::Ok();
    std::this_thread::sleep_for(std::chrono::milliseconds(100));
  }
  return FailedPreconditionError("node " + node_id + " does not write map " + map_id);
}

uint64_t MapVersion(const MapClient& client, const std::string& map_id) {
  RegionQuery probe;
  probe.map_id = map_id;
  probe.box_map = {0, 0, 0, 0.1, 0.1, 0.1};
  auto region = client.GetRegion(probe);
  return region.ok() ? region->map_version : 0;
}

// One layout: `nodes` (1 or 2) mapservers, node i pinned to core i; map i (of 2) written by
// node i % nodes, its robot through the same node.
StatusOr<json> RunLayout(const ScaleOutBenchOptions& options, const TrackingDrive& drive, int nodes) {
  char pattern[] = "/tmp/mapbench-scaleout-XXXXXX";
  if (mkdtemp(pattern) == nullptr) return UnavailableError("cannot create a temporary folder");
  const std::string dir = pattern;
  struct RemoveDir {
    std::string dir;
    ~RemoveDir() {
      std::error_code ignored;
      std::filesystem::remove_all(dir, ignored);
    }
  } remove_dir{dir};

  std::vector<std::unique_ptr<testdata::NatsServer>> nats;
  std::string url;
  if (options.nats_servers > 1) {
    auto cluster = testdata::NatsServer::StartCluster(dir + "/nats", options.nats_servers);
    if (!cluster.ok()) return cluster.status();
    nats = std::move(*cluster);
    url = testdata::NatsServer::UrlsOf(nats);
  } else {
    auto single = testdata::NatsServer::Start(dir + "/nats");
    if (!single.ok()) return single.status();
    url = (*single)->url();
    nats.push_back(std::move(*single));
  }
  const int replicas = options.nats_servers > 1 ? 3 : 1;

  std::vector<std::unique_ptr<ServerProcess>> servers;
  std::vector<std::string> node_ids;
  for (int i = 0; i < nodes; ++i) {
    const std::string id = "n" + std::to_string(i);
    const std::string work = dir + "/" + id;
    std::filesystem::create_directories(work);
    auto node = ServerProcess::Start(work, NodeConfig(options, work + "/var", url, id, replicas));
    if (!node.ok()) return node.status();
    MAPSERVER_RETURN_IF_ERROR(PinProcess((*node)->process().pid(), i));
    servers.push_back(std::move(*node));
    node_ids.push_back(id);
  }
  const auto admin_of = [&](int node) -> StatusOr<MapClient> {
    ClientOptions admin;
    admin.token = kAdminToken;
    return MapClient::Connect(servers[static_cast<size_t>(node)]->grpc_target(), admin);
  };
  constexpr int kMaps = 2;
  std::vector<std::string> tokens;
  for (int m = 0; m < kMaps; ++m) {
    const int node = m % nodes;
    auto admin = admin_of(node);
    if (!admin.ok()) return admin.status();
    MapSpec spec;
    spec.map_id = "m" + std::to_string(m);
    spec.origin = drive.origin;
    if (auto created = admin->CreateMap(spec); !created.ok()) return created.status();
    auto token = admin->RegisterRobot("robot" + std::to_string(m), spec.map_id, RobotRole::kMapper);
    if (!token.ok()) return token.status();
    tokens.push_back(*token);
    MAPSERVER_RETURN_IF_ERROR(WaitUntilWriter(*servers[static_cast<size_t>(node)], node_ids[static_cast<size_t>(node)],
                                              spec.map_id));
  }
  // Threads the maps' pipelines started since: pinned again, to be sure.
  for (int i = 0; i < nodes; ++i) MAPSERVER_RETURN_IF_ERROR(PinProcess(servers[static_cast<size_t>(i)]->process().pid(), i));

  const auto node_cpu_s = [&] {
    std::vector<double> out;
    for (const auto& s : servers) out.push_back(OtherProcessCpuSeconds(s->process().pid()));
    return out;
  };
  const auto nats_cpu_s = [&] {
    double sum = 0.0;
    for (const auto& n : nats) sum += OtherProcessCpuSeconds(n->pid());
    return sum;
  };
  const double period_s = kSensorPeriodS / options.rate;
  const BenchClock::time_point start = BenchClock::now() + std::chrono::milliseconds(300);
  const std::vector<double> nodes_cpu_start = node_cpu_s();
  const double nats_cpu_start = nats_cpu_s();
  std::vector<RobotResult> results(kMaps);
  std::vector<std::thread> robots;
  for (int m = 0; m < kMaps; ++m) {
    robots.emplace_back([&, m] {
      const RobotPlan plan{servers[static_cast<size_t>(m % nodes)]->grpc_target(), tokens[static_cast<size_t>(m)],
                           "robot" + std::to_string(m), "m" + std::to_string(m), options.frames_per_map, period_s, start};
      results[static_cast<size_t>(m)] = ReplayRobot(plan, drive.frames);
    });
  }
  for (std::thread& t : robots) t.join();
  for (const RobotResult& r : results) {
    if (!r.status.ok()) return r.status;
  }
  // Integrated: both maps hold every frame (a map's version counts its commits), asked of the
  // node that writes it.
  const uint64_t per_map = static_cast<uint64_t>(options.frames_per_map);
  std::vector<MapClient> writers;
  for (int m = 0; m < kMaps; ++m) {
    auto admin = admin_of(m % nodes);
    if (!admin.ok()) return admin.status();
    writers.push_back(std::move(*admin));
  }
  const auto give_up = BenchClock::now() + std::chrono::minutes(10);
  std::vector<BenchClock::time_point> done(kMaps, BenchClock::time_point::max());
  while (BenchClock::now() < give_up) {
    bool all = true;
    for (int m = 0; m < kMaps; ++m) {
      if (done[static_cast<size_t>(m)] != BenchClock::time_point::max()) continue;
      if (MapVersion(writers[static_cast<size_t>(m)], "m" + std::to_string(m)) >= per_map) {
        done[static_cast<size_t>(m)] = BenchClock::now();
      } else {
        all = false;
      }
    }
    if (all) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  const BenchClock::time_point integrated = *std::max_element(done.begin(), done.end());
  if (integrated == BenchClock::time_point::max()) return Status(StatusCode::kDeadlineExceeded, "the maps were not integrated in 10 min");
  const std::vector<double> nodes_cpu_end = node_cpu_s();
  const double nats_cpu = nats_cpu_s() - nats_cpu_start;
  for (auto& s : servers) (void)s->Stop();

  const double frames = static_cast<double>(kMaps) * static_cast<double>(per_map);
  const double span_s = std::chrono::duration<double>(integrated - start).count();
  std::vector<double> ack_ms;
  uint64_t acked = 0;
  for (const RobotResult& r : results) {
    ack_ms.insert(ack_ms.end(), r.ack_latency_ms.begin(), r.ack_latency_ms.end());
    acked += r.frames_acked;
  }
  json per_node = json::array();
  double nodes_cpu = 0.0;
  for (int i = 0; i < nodes; ++i) {
    const double cpu = nodes_cpu_end[static_cast<size_t>(i)] - nodes_cpu_start[static_cast<size_t>(i)];
    nodes_cpu += cpu;
    per_node.push_back({{"node", node_ids[static_cast<size_t>(i)]}, {"core", i}, {"cores_busy", cpu / span_s}});
  }
  return json{
      {"layout", nodes == 1 ? "one_node" : "two_nodes"},
      {"nodes", nodes},
      {"maps", kMaps},
      {"frames_in_all", frames},
      {"frames_acked", acked},
      {"offered_frames_per_s", kMaps / period_s},
      {"integrated_span_s", span_s},
      {"frames_per_s", frames / span_s},
      {"ack_latency_ms", {{"p50", Percentile(ack_ms, 0.5)}, {"p99", Percentile(ack_ms, 0.99)}, {"count", ack_ms.size()}}},
      // The mapserver processes' CPU (user + system, /proc) per frame, and the nats-server's.
      {"nodes_cpu_ms_per_frame", 1000.0 * nodes_cpu / frames},
      {"nats_cpu_ms_per_frame", 1000.0 * nats_cpu / frames},
      {"per_node", per_node},
  };
}

}  // namespace

int RunScaleOutBench(const ScaleOutBenchOptions& options, bool as_json) {
  spdlog::set_level(spdlog::level::warn);
  if (UsableCores() < 2) {
    std::fprintf(stderr, "mapbench scaleout: needs 2 usable cores (this process may use %d)\n", UsableCores());
    return 1;
  }
  auto drive = LoadTrackingDrive(options.data_dir, options.frames_per_map);
  if (!drive.ok()) {
    std::fprintf(stderr, "mapbench scaleout: %s\n", drive.status().ToString().c_str());
    return 1;
  }
  json out = {{"benchmark", "scaleout"},
              {"data", "kitti-tracking-0000 (real HDL-64 scans, OXTS poses provided), one robot per map"},
              {"storage", "jetstream"},
              {"nats_servers", options.nats_servers},
              {"estimator", options.estimator},
              {"rate", options.rate},
              {"frames_per_map", options.frames_per_map},
              {"flush_interval_s", options.flush_interval_s},
              {"cluster_refresh_interval_s", options.refresh_interval_s},
              {"pinning", "node i on core i (every thread, as taskset -a -p); nats-server and robots unpinned"},
              {"usable_cores", UsableCores()},
              {"layouts", json::array()}};
  std::vector<double> fps;
  for (const int nodes : {1, 2}) {
    auto run = RunLayout(options, *drive, nodes);
    if (!run.ok()) {
      std::fprintf(stderr, "mapbench scaleout: %d node(s): %s\n", nodes, run.status().ToString().c_str());
      return 1;
    }
    fps.push_back((*run)["frames_per_s"].get<double>());
    if (!as_json) {
      std::printf("%s: %.2f frames/s in all, ack p50 %.0f ms p99 %.0f ms, nodes %.0f CPU ms/frame, nats-server %.0f\n",
                  (*run)["layout"].get<std::string>().c_str(), fps.back(), (*run)["ack_latency_ms"]["p50"].get<double>(),
                  (*run)["ack_latency_ms"]["p99"].get<double>(), (*run)["nodes_cpu_ms_per_frame"].get<double>(),
                  (*run)["nats_cpu_ms_per_frame"].get<double>());
    }
    out["layouts"].push_back(std::move(*run));
  }
  out["two_nodes_over_one_node"] = fps[1] / fps[0];
  out["goal_1_7x_met"] = fps[1] / fps[0] >= 1.7;
  if (as_json) {
    std::cout << out.dump(2) << "\n";
  } else {
    std::printf("two nodes / one node: %.2fx (goal 1.7x)\n", fps[1] / fps[0]);
  }
  return 0;
}

}  // namespace mapserver::bench
