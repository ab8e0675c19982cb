#include "tests/bench/fleet_bench.h"

#include <spdlog/spdlog.h>
#include <stdlib.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <map>
#include <mutex>
#include <optional>
#include <nlohmann/json.hpp>
#include <thread>
#include <vector>

#include "client/ingest_session.h"
#include "client/map_client.h"
#include "client/replay_source.h"
#include "edge/robot_estimator.h"
#include "server/config.h"
#include "server/core/dynamics/range_image.h"
#include "server/ingest_hub.h"
#include "server/server.h"
#include "tests/bench/bench_stats.h"
#include "tests/bench/cpu_time.h"
#include "tests/bench/robot_replay.h"
#include "tests/testdata/nats_server.h"
#include "tests/testdata/prometheus_text.h"

#include <httplib.h>

namespace mapserver::bench {
namespace {

using namespace ::mapserver::client;  // the client library these tests drive

using nlohmann::json;
using Clock = BenchClock;

constexpr const char* kAdminToken = "fleet-bench-admin-token-000000";
constexpr double kRealTimeMaxLagS = 1.0;  // see real_time below

// Mean wall time per frame of each pipeline stage of map "fleet" [ms], read from the server's
// /metrics (the Prometheus histograms' _sum / _count).
json StageMeansFromMetrics(int http_port, const std::string& token) {
  httplib::Client http("127.0.0.1", http_port);
  auto response = http.Get("/metrics", {{"Authorization", "Bearer " + token}});
  json out = json::object();
  if (!response || response->status != 200) return out;
  std::map<std::string, double> values = testdata::PrometheusSamples(response->body);
  for (const char* stage : {"estimate", "integrate", "durable_to_integrated"}) {
    const std::string labels = std::string("{map=\"fleet\",stage=\"") + stage + "\"}";
    const double count = values["mapserver_pipeline_stage_seconds_count" + labels];
    if (count > 0) out[stage] = 1000.0 * values["mapserver_pipeline_stage_seconds_sum" + labels] / count;
  }
  return out;
}

double SecondsSince(Clock::time_point start, Clock::time_point t) {
  return std::chrono::duration<double>(t - start).count();
}

// The range image of the robots' sensor: the HDL-64's, or one row per beam of a derived one.
dynamics::RangeImageConfig SensorImage(const FleetBenchOptions& options) {
  dynamics::RangeImageConfig image;
  image.height = options.beams;
  return image;
}

// Every `rows_per_beam`-th ring of each frame (DERIVED scans of a sensor with fewer beams).
void KeepBeams(int rows_per_beam, std::vector<ReplayFrame>* frames) {
  for (ReplayFrame& f : *frames) {
    const std::vector<size_t> kept =
        dynamics::PointsOfEveryNthRow(f.scan.points_sensor, rows_per_beam, dynamics::RangeImageConfig{});
    Scan derived = f.scan;
    derived.points_sensor.clear();
    derived.ring.clear();
    for (const size_t i : kept) {
      derived.points_sensor.push_back(f.scan.points_sensor[i]);
      if (f.scan.has_ring()) derived.ring.push_back(f.scan.ring[i]);
    }
    f.scan = std::move(derived);
  }
}

// The probabilities of `frames` (in order) by the estimator the server would run, run as a robot
// would (edge/robot_estimator.h), and the mean
// wall time per frame [ms] in `ms_per_frame`.
StatusOr<std::vector<DynamicProbabilitiesPerPoint>> EstimateOnClient(const FleetBenchOptions& options,
                                                                     const std::vector<ReplayFrame>& frames,
                                                                     double* ms_per_frame) {
  auto estimate = edge::MakeRobotEstimator({options.estimator, options.model_dir, SensorImage(options)});
  if (!estimate.ok()) return estimate.status();
  std::vector<DynamicProbabilitiesPerPoint> out;
  const Clock::time_point start = Clock::now();
  for (const ReplayFrame& f : frames) {
    IngestFrame frame;
    frame.scan = f.scan;
    frame.T_map_sensor = f.T_map_sensor;
    MAPSERVER_RETURN_IF_ERROR((*estimate)(frame));
    out.push_back(std::move(frame.probabilities));
  }
  *ms_per_frame = frames.empty() ? 0.0 : 1000.0 * SecondsSince(start, Clock::now()) / static_cast<double>(frames.size());
  return out;
}

// `origin`: the map's origin, the fix the frames' poses were converted at (ENU there).
StatusOr<json> RunOnce(const FleetBenchOptions& options, const std::vector<ReplayFrame>& source,
                       const std::vector<DynamicProbabilitiesPerPoint>& client_estimates, const Geodetic& origin,
                       int robots) {
  char pattern[] = "/tmp/mapbench-fleet-XXXXXX";
  if (mkdtemp(pattern) == nullptr) return UnavailableError("cannot create a temporary data folder");
  const std::string data_dir = pattern;
  ServerConfig config;
  config.data_dir = data_dir;
  config.grpc.port = 0;
  config.http.port = 0;
  config.grpc.shutdown_grace_s = 1.0;
  config.auth.admin_token = kAdminToken;
  config.dynamics.estimator = options.estimator;
  config.pipeline.workers = options.workers;
  config.pipeline.estimate_workers = options.estimate_workers;
  config.pipeline.nice = options.pipeline_nice;
  config.storage.flush_interval_s = options.flush_interval_s;
  config.maps.ray_tracing = options.ray_tracing;
  config.dynamics.cnn_output_block_in_cpp = options.cnn_output_block_in_cpp;
  config.dynamics.image = SensorImage(options);
  if (!options.model_dir.empty()) config.dynamics.model_dir = options.model_dir;
  std::unique_ptr<testdata::NatsServer> nats;
  if (options.storage_engine == "jetstream") {
    auto started = testdata::NatsServer::Start(data_dir + "/nats");
    if (!started.ok()) return started.status();
    nats = std::move(*started);
    config.storage.engine = "jetstream";
    config.storage.jetstream_url = nats->url();
  }
  auto server = MapServer::Start(config);
  if (!server.ok()) return server.status();
  const std::string target = (*server)->grpc_endpoint();

  ClientOptions admin_options;
  admin_options.token = kAdminToken;
  auto admin = MapClient::Connect(target, admin_options);
  if (!admin.ok()) return admin.status();
  MapSpec spec;
  spec.map_id = "fleet";
  spec.origin = origin;
  if (auto created = admin->CreateMap(spec); !created.ok()) return created.status();
  std::vector<std::string> tokens;
  for (int r = 0; r < robots; ++r) {
    auto token = admin->RegisterRobot("robot" + std::to_string(r), "fleet", RobotRole::kMapper);
    if (!token.ok()) return token.status();
    tokens.push_back(*token);
  }

  Eigen::Vector3d center = Eigen::Vector3d::Zero();
  if (source.front().T_map_sensor) center = source.front().T_map_sensor->translation();
  // The planner: the same 40 m x 40 m x 8 m box around the start of the drive over gRPC and, half
  // a period later, over HTTP (JSON), each every query_period_s, while the robots stream; then as
  // many queries of each on the idle server (the same map, every frame integrated) as the peer.
  RegionQuery q;
  q.map_id = "fleet";
  q.box_map = {center.x() - 20, center.y() - 20, center.z() - 4, center.x() + 20, center.y() + 20, center.z() + 4};
  q.min_reflectance = 0.5f;
  char http_box[256];
  std::snprintf(http_box, sizeof(http_box), "/api/v1/maps/fleet/region?box=%.3f,%.3f,%.3f,%.3f,%.3f,%.3f&min_reflectance=0.5",
                q.box_map.min_x_m, q.box_map.min_y_m, q.box_map.min_z_m, q.box_map.max_x_m, q.box_map.max_y_m, q.box_map.max_z_m);
  httplib::Client http("127.0.0.1", (*server)->http_port());
  http.set_read_timeout(120, 0);
  const httplib::Headers http_auth = {{"Authorization", std::string("Bearer ") + kAdminToken}};
  size_t cells_last = 0;
  const auto grpc_query_ms = [&]() -> std::optional<double> {
    const auto t0 = Clock::now();
    auto region = admin->GetRegion(q);
    if (!region.ok()) return std::nullopt;
    cells_last = region->cells.size();
    return 1000.0 * std::chrono::duration<double>(Clock::now() - t0).count();
  };
  const auto http_query_ms = [&]() -> std::optional<double> {
    const auto t0 = Clock::now();
    auto response = http.Get(http_box, http_auth);
    if (!response || response->status != 200) return std::nullopt;
    return 1000.0 * std::chrono::duration<double>(Clock::now() - t0).count();
  };
  const auto half_period = std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(0.5 * options.query_period_s));
  std::atomic<bool> stop{false};
  std::vector<double> query_ms, http_query_ms_loaded;
  std::thread planner([&] {
    auto next = Clock::now();
    while (!stop.load()) {
      if (auto ms = grpc_query_ms()) query_ms.push_back(*ms);
      std::this_thread::sleep_until(next + half_period);
      if (auto ms = http_query_ms()) http_query_ms_loaded.push_back(*ms);
      next += 2 * half_period;
      std::this_thread::sleep_until(next);
    }
  });

  const double period_s = kSensorPeriodS / options.rate;
  const Clock::time_point start = Clock::now() + std::chrono::milliseconds(200);
  const double cpu_start_s = ProcessCpuSeconds();
  const double planner_cpu_start_s = ThreadCpuSeconds(planner.native_handle());
  const double nats_cpu_start_s = nats ? OtherProcessCpuSeconds(nats->pid()) : 0.0;
  std::vector<RobotResult> results(static_cast<size_t>(robots));
  std::vector<std::thread> threads;
  for (int r = 0; r < robots; ++r) {
    threads.emplace_back([&, r] {
      const RobotPlan plan{target, tokens[static_cast<size_t>(r)], "robot" + std::to_string(r), "fleet",
                           options.frames_per_robot, period_s, start};
      results[static_cast<size_t>(r)] = ReplayRobot(plan, source, client_estimates);
    });
  }
  for (std::thread& t : threads) t.join();
  Clock::time_point last_send = start;
  for (const RobotResult& r : results) last_send = std::max(last_send, r.last_send);
  // Integration: every frame of every robot committed (the map version counts commits).
  const uint64_t total = static_cast<uint64_t>(robots) * static_cast<uint64_t>(options.frames_per_robot);
  uint64_t version = 0;
  const auto give_up = Clock::now() + std::chrono::minutes(10);
  while (version < total && Clock::now() < give_up) {
    RegionQuery probe;
    probe.map_id = "fleet";
    probe.box_map = {0, 0, 0, 0.1, 0.1, 0.1};
    if (auto r = admin->GetRegion(probe); r.ok()) version = r->map_version;
    if (version < total) std::this_thread::sleep_for(std::chrono::milliseconds(20));
  }
  const Clock::time_point integrated = Clock::now();
  const double cpu_s = ProcessCpuSeconds() - cpu_start_s;
  const double planner_cpu_s = ThreadCpuSeconds(planner.native_handle()) - planner_cpu_start_s;
  const double nats_cpu_s = nats ? OtherProcessCpuSeconds(nats->pid()) - nats_cpu_start_s : 0.0;
  stop = true;
  planner.join();
  std::vector<double> query_idle_ms, http_query_idle_ms;
  for (size_t i = 0; i < std::max(query_ms.size(), http_query_ms_loaded.size()); ++i) {
    if (auto ms = grpc_query_ms()) query_idle_ms.push_back(*ms);
    if (auto ms = http_query_ms()) http_query_idle_ms.push_back(*ms);
  }
  const json stage_mean_ms = StageMeansFromMetrics((*server)->http_port(), kAdminToken);
  json last_pose_sources = json::object();
  for (int r = 0; r < robots; ++r) {
    const std::string id = "robot" + std::to_string(r);
    if (auto pose = admin->GetPose(id); pose.ok()) last_pose_sources[id] = std::string(PoseSourceName(pose->source));
  }
  (*server)->Shutdown();
  nats.reset();
  std::error_code ignored;
  std::filesystem::remove_all(data_dir, ignored);

  std::vector<double> ack_ms;
  uint64_t frames_acked = 0, points_acked = 0;
  double robots_cpu_s = 0.0;
  for (const RobotResult& r : results) {
    if (!r.status.ok()) return r.status;
    robots_cpu_s += r.thread_cpu_s;
    ack_ms.insert(ack_ms.end(), r.ack_latency_ms.begin(), r.ack_latency_ms.end());
    frames_acked += r.frames_acked;
    points_acked += r.points_acked;
  }
  if (version < total) {
    return Status(StatusCode::kDeadlineExceeded, "integration did not finish: map version " + std::to_string(version) + " of " +
                                 std::to_string(total));
  }
  const double sent_s = SecondsSince(start, last_send);
  const double integrated_s = SecondsSince(start, integrated);
  const double offered_fps = robots / period_s;
  const double sustained_fps = static_cast<double>(total) / integrated_s;
  const double lag_s = SecondsSince(last_send, integrated);
  const double ack_p99_ms = Percentile(ack_ms, 0.99);
  // Kept pace: integration sustained the offered rate and ended at most a second (10 frames at
  // 10 Hz) behind the last frame; a longer run of a pipeline that falls behind only falls further.
  const bool real_time = sustained_fps >= 0.95 * offered_fps && lag_s <= kRealTimeMaxLagS;
  return json{
      {"robots", robots},
      {"frames_per_robot", options.frames_per_robot},
      {"offered_frames_per_s", offered_fps},
      {"frames_acked", frames_acked},
      {"points_acked", points_acked},
      {"send_span_s", sent_s},
      {"integrated_span_s", integrated_s},
      {"acked_frames_per_s", static_cast<double>(frames_acked) / sent_s},
      {"sustained_frames_per_s", sustained_fps},
      {"sustained_points_per_s", static_cast<double>(points_acked) / integrated_s},
      {"integration_lag_after_last_frame_s", lag_s},
      {"real_time", real_time},
      // Issue 5's target: one robot at 10 Hz (or faster) in real time with ack p99 under 200 ms.
      {"meets_fleet_target", robots == 1 && offered_fps >= 10.0 - 1e-9 && real_time && ack_p99_ms < 200.0},
      // Everything in this process (server pipeline, storage, robots' clients, planner) while the
      // frames were sent and integrated, per frame, and as cores busy on average: real time on
      // H cores needs cpu_ms_per_frame below about 1000 * H / offered fps.
      {"cpu_ms_per_frame", 1000.0 * cpu_s / static_cast<double>(total)},
      {"cores_busy", cpu_s / integrated_s},
      // The same without the threads that play the robots and the planner (their client-side
      // encoding, sending, receiving and parsing): what the server spent. The clients' gRPC
      // library threads and the robots' ack readers stay in it, so it is an upper bound.
      {"server_cpu_ms_per_frame", 1000.0 * (cpu_s - robots_cpu_s - planner_cpu_s) / static_cast<double>(total)},
      // The nats-server's own process (storage_engine jetstream; 0 otherwise), not in the above.
      {"jetstream_server_cpu_ms_per_frame", 1000.0 * nats_cpu_s / static_cast<double>(total)},
      {"bench_clients_cpu_ms_per_frame",
       {{"robots", 1000.0 * robots_cpu_s / static_cast<double>(total)},
        {"planner", 1000.0 * planner_cpu_s / static_cast<double>(total)}}},
      // Wall time per frame of the map's pipeline stages (server /metrics): estimate and
      // integrate overlap (two stages per map), so real time needs each below 1000 / offered fps.
      {"stage_mean_ms", stage_mean_ms},
      {"last_pose_sources", last_pose_sources},
      {"ack_latency_ms", {{"p50", Percentile(ack_ms, 0.5)}, {"p99", ack_p99_ms},
                          {"max", Percentile(ack_ms, 1.0)}, {"count", ack_ms.size()}}},
      {"region_query_ms", {{"p50", Percentile(query_ms, 0.5)}, {"p99", Percentile(query_ms, 0.99)},
                           {"count", query_ms.size()}, {"cells_last", cells_last}}},
      // The same queries on the idle server after the run, and over HTTP during and after it:
      // reads are isolated from ingest when the loaded figures stay near the idle ones.
      {"region_query_idle_ms", LatencySummary(query_idle_ms)},
      {"http_region_query_ms", LatencySummary(http_query_ms_loaded)},
      {"http_region_query_idle_ms", LatencySummary(http_query_idle_ms)},
      {"region_p50_loaded_over_idle", Percentile(query_ms, 0.5) / Percentile(query_idle_ms, 0.5)},
      {"http_region_p50_loaded_over_idle",
       Percentile(http_query_ms_loaded, 0.5) / Percentile(http_query_idle_ms, 0.5)},
  };
}

}  // namespace

int RunFleetBench(const FleetBenchOptions& options, bool as_json) {
  spdlog::set_level(spdlog::level::warn);
  auto drive = LoadTrackingDrive(options.data_dir, options.frames_per_robot);
  if (!drive.ok()) {
    std::fprintf(stderr, "mapbench fleet: %s\n", drive.status().ToString().c_str());
    return 1;
  }
  const Geodetic origin = drive->origin;
  const StatusOr<int> rows_per_beam = dynamics::Hdl64RowsPerBeam(options.beams);
  if (!rows_per_beam.ok()) {
    std::fprintf(stderr, "mapbench fleet: --%s\n", rows_per_beam.status().message().c_str());
    return 2;
  }
  if (*rows_per_beam > 1) KeepBeams(*rows_per_beam, &drive->frames);
  if (options.poses_withheld) {
    for (size_t i = 1; i < drive->frames.size(); ++i) drive->frames[i].T_map_sensor.reset();
  }
  const std::vector<ReplayFrame>& frames = drive->frames;
  // Estimation on the robots' side, before the timed run: the same estimator over the frames in
  // order (its motion prior keeps the history of one robot; every robot replays these frames).
  std::vector<DynamicProbabilitiesPerPoint> client_estimates;
  double client_estimate_ms = 0.0;
  if (options.estimate_on_client) {
    StatusOr<std::vector<DynamicProbabilitiesPerPoint>> estimates = EstimateOnClient(options, frames, &client_estimate_ms);
    if (!estimates.ok()) {
      std::fprintf(stderr, "mapbench fleet: --estimate-on-client: %s\n", estimates.status().ToString().c_str());
      return 1;
    }
    client_estimates = std::move(*estimates);
  }
  const std::string scans = *rows_per_beam == 1
                                ? "real HDL-64 scans"
                                : std::to_string(options.beams) + "-beam scans DERIVED from the real HDL-64 ones (1 ring in " +
                                      std::to_string(*rows_per_beam) + " kept)";
  json out = {{"benchmark", "fleet"},
              {"data", options.poses_withheld
                           ? "kitti-tracking-0000 (" + scans + ", OXTS pose of the first frame of each loop only)"
                           : "kitti-tracking-0000 (" + scans + ", OXTS poses provided)"},
              {"beams", options.beams},
              {"poses_withheld", options.poses_withheld},
              {"transport", "gRPC over loopback, one IngestSession per robot with its own token"},
              {"estimator", options.estimator},
              {"pipeline_workers", options.workers},
              {"pipeline_estimate_workers", options.estimate_workers},
              {"pipeline_nice", options.pipeline_nice},
              {"flush_interval_s", options.flush_interval_s},
              {"ray_tracing", options.ray_tracing},
              {"cnn_output_block_in_cpp", options.cnn_output_block_in_cpp},
              {"model_dir", options.model_dir.empty() ? std::string("committed models/dynamics") : options.model_dir},
              {"rate", options.rate},
              {"estimate_on_client", options.estimate_on_client},
              {"storage_engine", options.storage_engine},
              {"client_estimate_ms_per_frame", options.estimate_on_client ? json(client_estimate_ms) : json(nullptr)},
              {"hardware_threads", std::thread::hardware_concurrency()},
              {"usable_cores", UsableCores()},
              {"runs", json::array()}};
  for (int robots : options.robots) {
    auto run = RunOnce(options, frames, client_estimates, origin, robots);
    if (!run.ok()) {
      std::fprintf(stderr, "mapbench fleet: %d robots: %s\n", robots, run.status().ToString().c_str());
      return 1;
    }
    if (!as_json) {
      const json& stages = (*run)["stage_mean_ms"];
      const auto stage = [&](const char* name) { return stages.contains(name) ? stages[name].get<double>() : std::nan(""); };
      std::printf("%d robot(s): %.2f frames/s sustained (offered %.1f), %.0f CPU ms/frame (server %.0f, %.2f cores busy), "
                  "stages estimate %.0f / integrate %.0f ms, ack p50 %.1f ms p99 %.1f ms, "
                  "region p50 %.1f ms p99 %.1f ms (idle %.1f / %.1f), HTTP region p50 %.1f ms p99 %.1f ms "
                  "(idle %.1f / %.1f), lag %.2f s\n",
                  robots, (*run)["sustained_frames_per_s"].get<double>(), (*run)["offered_frames_per_s"].get<double>(),
                  (*run)["cpu_ms_per_frame"].get<double>(), (*run)["server_cpu_ms_per_frame"].get<double>(),
                  (*run)["cores_busy"].get<double>(), stage("estimate"),
                  stage("integrate"),
                  (*run)["ack_latency_ms"]["p50"].get<double>(), (*run)["ack_latency_ms"]["p99"].get<double>(),
                  (*run)["region_query_ms"]["p50"].get<double>(), (*run)["region_query_ms"]["p99"].get<double>(),
                  (*run)["region_query_idle_ms"]["p50"].get<double>(), (*run)["region_query_idle_ms"]["p99"].get<double>(),
                  (*run)["http_region_query_ms"]["p50"].get<double>(), (*run)["http_region_query_ms"]["p99"].get<double>(),
                  (*run)["http_region_query_idle_ms"]["p50"].get<double>(),
                  (*run)["http_region_query_idle_ms"]["p99"].get<double>(),
                  (*run)["integration_lag_after_last_frame_s"].get<double>());
    }
    out["runs"].push_back(std::move(*run));
  }
  if (as_json) std::cout << out.dump(2) << "\n";
  return 0;
}

}  // namespace mapserver::bench
