// mapbench: speed and memory benchmarks of the mapping engine, each measured against a peer run
// in the same process on the same input (OctoMap), printed as JSON with --json.
//
//   mapbench integrate [--scan FILE] [--labels FILE] [--resolutions 0.2,0.1] [--repeat 3] --json
//   mapbench soak [--scans 10000] --json
//   mapbench dynamics [--repeat 5] --json     ms per scan by stage of every dynamics estimator
//   mapbench frames [--frames 100] --json     bytes and ms per frame of each point encoding
//   mapbench city [--laps 8] [--budget-mb 64] --json   a map larger than its memory budget
#include <octomap/OcTree.h>

#include <CLI/CLI.hpp>
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <nlohmann/json.hpp>

#include "tests/bench/changes_bench.h"
#include "tests/bench/city_bench.h"
#include "tests/bench/fleet_bench.h"
#include "tests/bench/frames_bench.h"
#include "tests/bench/scaleout_bench.h"
#include <string>
#include <vector>

#include <opencv2/core/utility.hpp>

#include "readers/kitti_odometry.h"
#include "readers/labelled_scans.h"
#include "server/core/dynamics/estimators.h"
#include "readers/kitti_velodyne.h"
#include "readers/semantic_kitti.h"
#include "server/core/mapping/multi_class_map.h"

namespace mapserver {
namespace {

using Clock = std::chrono::steady_clock;
using nlohmann::json;

double MsSince(Clock::time_point t0) {
  return std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
}

double Median(std::vector<double> v) {
  std::sort(v.begin(), v.end());
  return v.empty() ? 0.0 : v[v.size() / 2];
}

std::string DefaultDataDir() {
  if (const char* d = std::getenv("MAPSERVER_DATA_DIR")) return d;
  return MAPSERVER_DEFAULT_DATA_DIR;
}

int Fail(const Status& s) {
  std::cerr << "mapbench: " << s.ToString() << "\n";
  return 1;
}

// Per-point probabilities from SemanticKITTI labels (certain), or all static without labels.
std::vector<DynamicProbabilities> ProbabilitiesFromLabels(const std::string& labels_path, size_t n) {
  std::vector<DynamicProbabilities> probs;
  if (labels_path.empty() || !std::filesystem::exists(labels_path)) return probs;
  auto labels = readers::ReadSemanticKittiLabels(labels_path, n);
  if (!labels.ok()) return probs;
  probs.reserve(n);
  for (const readers::SemanticLabel& l : *labels) {
    probs.push_back(
        DynamicProbabilities::Certain(readers::DynamicTypeOfSemanticClass(l.semantic_class)));
  }
  return probs;
}

json RunOurs(const mapping::MapConfig& config, const mapping::ScanInput& input, int threads,
             int repeat) {
  std::vector<double> ms;
  mapping::MapStats stats;
  mapping::IntegrationStats last;
  for (int r = 0; r < repeat; ++r) {
    auto map = std::move(*mapping::MultiClassMap::Create(config));
    const auto t0 = Clock::now();
    last = map->Integrate(input, threads);
    ms.push_back(MsSince(t0));
    stats = map->Stats();
  }
  return {{"ms_per_scan", Median(ms)},
          {"ms_runs", ms},
          {"threads", threads},
          {"map_bytes", stats.memory_bytes},
          {"known_cells", stats.known_cells},
          {"rich_cells", stats.rich_cells},
          {"blocks", stats.blocks},
          {"bytes_per_known_cell",
           stats.known_cells ? static_cast<double>(stats.memory_bytes) / stats.known_cells : 0.0},
          {"rays", last.rays.rays},
          {"hits", last.rays.hits},
          {"clipped", last.rays.clipped},
          {"traced", last.rays.traced},
          {"cell_steps", last.rays.steps},
          {"cells_touched", last.cells_touched},
          {"cells_with_breaks", last.cells_with_breaks}};
}

json RunOctomap(const Scan& scan, double resolution, double max_range, int repeat) {
  octomap::Pointcloud pc;
  pc.reserve(scan.size());
  for (const PointXYZI& p : scan.points_sensor) pc.push_back(p.x, p.y, p.z);
  std::vector<double> ms;
  size_t bytes = 0, leaves = 0, nodes = 0;
  for (int r = 0; r < repeat; ++r) {
    octomap::OcTree tree(resolution);
    const auto t0 = Clock::now();
    tree.insertPointCloud(pc, octomap::point3d(0, 0, 0), max_range);
    ms.push_back(MsSince(t0));
    bytes = tree.memoryUsage();
    leaves = tree.getNumLeafNodes();
    nodes = tree.size();
  }
  return {{"ms_per_scan", Median(ms)}, {"ms_runs", ms}, {"memory_usage_bytes", bytes},
          {"leaf_nodes", leaves}, {"nodes", nodes}};
}

int Integrate(const std::string& scan_path, const std::string& labels_path,
              const std::vector<double>& resolutions, double max_range, int repeat,
              int octomap_repeat, mapping::RayTracing ray_tracing, bool as_json) {
  auto scan = readers::ReadKittiVelodyneBin(scan_path);
  if (!scan.ok()) return Fail(scan.status());
  const auto probs = ProbabilitiesFromLabels(labels_path, scan->size());
  mapping::ScanInput input;
  input.points_sensor = scan->points_sensor;
  input.probabilities = probs;
  json out = {{"benchmark", "integrate"},
              {"scan", scan_path},
              {"points", scan->size()},
              {"probabilities", probs.empty() ? "all static" : "SemanticKITTI labels (certain)"},
              {"max_range_m", max_range},
              {"ray_tracing", mapping::RayTracingName(ray_tracing)},
              {"peer", "octomap::OcTree::insertPointCloud (liboctomap 1.9), same scan, resolution, range"},
              {"results", json::array()}};
  for (double res : resolutions) {
    mapping::MapConfig config;
    config.voxel_size_m = res;
    config.max_range_m = max_range;
    config.ray_tracing = ray_tracing;
    const json one = RunOurs(config, input, 1, repeat);
    const json two = RunOurs(config, input, 2, repeat);
    const json om = RunOctomap(*scan, res, max_range, octomap_repeat);
    const double om_ms = om["ms_per_scan"].get<double>();
    json r = {{"voxel_size_m", res},
              {"ours_1_thread", one},
              {"ours_2_threads", two},
              {"octomap", om},
              {"speedup_vs_octomap_1_thread", om_ms / one["ms_per_scan"].get<double>()},
              {"speedup_vs_octomap_2_threads", om_ms / two["ms_per_scan"].get<double>()},
              {"memory_ratio_ours_over_octomap",
               one["map_bytes"].get<double>() / om["memory_usage_bytes"].get<double>()}};
    out["results"].push_back(r);
    if (!as_json) {
      std::printf("%.2f m: ours %.1f ms (1 thread), %.1f ms (2 threads); octomap %.1f ms; "
                  "speed-up %.1fx / %.1fx; memory ours %zu B vs octomap %zu B (ratio %.2f)\n",
                  res, one["ms_per_scan"].get<double>(), two["ms_per_scan"].get<double>(), om_ms,
                  r["speedup_vs_octomap_1_thread"].get<double>(),
                  r["speedup_vs_octomap_2_threads"].get<double>(), one["map_bytes"].get<size_t>(),
                  om["memory_usage_bytes"].get<size_t>(),
                  r["memory_ratio_ours_over_octomap"].get<double>());
    }
  }
  if (as_json) std::cout << out.dump(2) << "\n";
  return 0;
}

// Integrates the real frames of kitti00-semantic-mini (with their poses) over and over.
int Soak(const std::string& data_dir, int scans, double resolution, mapping::RayTracing ray_tracing,
         bool as_json) {
  const std::string root = data_dir + "/kitti00-semantic-mini";
  auto poses = readers::ReadKittiOdometryPoses(root + "/poses.txt");
  if (!poses.ok()) return Fail(poses.status());
  auto calib = readers::ReadKittiOdometryCalib(root + "/calib.txt");
  if (!calib.ok()) return Fail(calib.status());
  const auto lidar = readers::LidarPosesFromCameraPoses(*poses, calib->T_cam0_velo);
  std::vector<Scan> frames;
  std::vector<std::vector<DynamicProbabilities>> probs;
  for (size_t i = 0; i < lidar.size(); ++i) {
    char name[64];
    std::snprintf(name, sizeof(name), "/velodyne/%06zu.bin", i);
    auto s = readers::ReadKittiVelodyneBin(root + name);
    if (!s.ok()) return Fail(s.status());
    std::snprintf(name, sizeof(name), "/labels/%06zu.label", i);
    probs.push_back(ProbabilitiesFromLabels(root + name, s->size()));
    frames.push_back(std::move(*s));
  }
  mapping::MapConfig config;
  config.voxel_size_m = resolution;
  config.ray_tracing = ray_tracing;
  auto map = std::move(*mapping::MultiClassMap::Create(config));
  json checkpoints = json::array();
  const auto t0 = Clock::now();
  int next = 10;
  size_t rays = 0, traced = 0, steps = 0;
  for (int k = 1; k <= scans; ++k) {
    const size_t f = static_cast<size_t>(k - 1) % frames.size();
    mapping::ScanInput in;
    in.points_sensor = frames[f].points_sensor;
    in.probabilities = probs[f];
    in.T_map_sensor = lidar[f];
    const mapping::IntegrationStats is = map->Integrate(in, 1);
    rays += is.rays.rays;
    traced += is.rays.traced;
    steps += is.rays.steps;
    if (k == next || k == scans) {
      const mapping::MapStats st = map->Stats();
      checkpoints.push_back({{"scans", k},
                             {"map_bytes", st.memory_bytes},
                             {"known_cells", st.known_cells},
                             {"rich_cells", st.rich_cells},
                             {"bytes_per_known_cell", static_cast<double>(st.memory_bytes) / st.known_cells},
                             {"elapsed_s", MsSince(t0) / 1000.0},
                             {"rays_per_scan", static_cast<double>(rays) / k},
                             {"traced_per_scan", static_cast<double>(traced) / k},
                             {"cell_steps_per_scan", static_cast<double>(steps) / k}});
      if (!as_json) std::cout << checkpoints.back().dump() << "\n";
      if (k == next) next *= 10;
    }
  }
  if (as_json) {
    std::cout << json{{"benchmark", "soak"}, {"frames", frames.size()}, {"voxel_size_m", resolution},
                      {"break_window", config.break_window},
                      {"ray_tracing", mapping::RayTracingName(ray_tracing)}, {"checkpoints", checkpoints}}.dump(2)
              << "\n";
  }
  return 0;
}

// Every dynamics estimator on the real frames of kitti00-semantic-mini (124k points each): frames
// 0..4 build the motion history, frame 5 is timed `repeat` times (each time after re-feeding
// frame 4, so the history is the same). One thread: OpenCV is set to a single thread and our code
// is single-threaded per scan.
int Dynamics(const std::string& data_dir, int repeat, bool as_json) {
  cv::setNumThreads(1);
  auto scans = readers::LoadSemanticKitti(data_dir + "/kitti00-semantic-mini");
  if (!scans.ok()) return Fail(scans.status());
  if (scans->size() < 2) return Fail(InvalidArgumentError("kitti00-semantic-mini: need at least 2 frames"));
  const readers::LabelledScan& timed = scans->back();
  const auto frame_of = [](const readers::LabelledScan& s) {
    return dynamics::DynamicsFrame{s.points_sensor, s.T_map_sensor, s.has_pose, s.timestamp_s};
  };
  json out = {{"command", "dynamics"},
              {"scan", {{"file", "kitti00-semantic-mini/velodyne/" + std::to_string(timed.frame) + " (real KITTI seq. 00)"},
                        {"points", timed.points_sensor.size()}}},
              {"threads", 1},
              {"repeat", repeat},
              {"thesis_reference_ms", {{"features_and_forest_i7", 690}, {"cnn_gtx980", 47.3}}},
              {"targets_ms", {{"range_image_and_modalities", 10}, {"cnn_path", 100}, {"forest_path", 500}}},
              {"estimators", json::object()}};
  for (const std::string& name : dynamics::DynamicsEstimatorNames()) {
    dynamics::DynamicsConfig c;
    c.estimator = name;
    auto e = dynamics::MakeDynamicsEstimator(c);
    if (!e.ok()) {
      out["estimators"][name] = {{"skipped", e.status().ToString()}};
      continue;
    }
    for (size_t i = 0; i + 1 < scans->size(); ++i) {
      if (auto p = (*e)->Estimate(frame_of((*scans)[i])); !p.ok()) return Fail(p.status());
    }
    std::vector<double> total, image, motion, features, inference, back;
    for (int r = 0; r < repeat; ++r) {
      (*e)->Reset();
      for (size_t i = scans->size() >= 4 ? scans->size() - 4 : 0; i + 1 < scans->size(); ++i) {
        if (auto p = (*e)->Estimate(frame_of((*scans)[i])); !p.ok()) return Fail(p.status());
      }
      const auto t0 = Clock::now();
      auto p = (*e)->Estimate(frame_of(timed));
      total.push_back(MsSince(t0));
      if (!p.ok()) return Fail(p.status());
      const dynamics::DynamicsStageTimes& t = (*e)->last_stage_times();
      image.push_back(t.range_image_ms);
      motion.push_back(t.motion_prior_ms);
      features.push_back(t.features_ms);
      inference.push_back(t.inference_ms);
      back.push_back(t.back_projection_ms);
    }
    out["estimators"][name] = {{"ms_per_scan_median", Median(total)},
                               {"stages_ms_median",
                                {{"range_image_and_modalities", Median(image)},
                                 {"motion_prior", Median(motion)},
                                 {"features", Median(features)},
                                 {"inference", Median(inference)},
                                 {"back_projection", Median(back)}}}};
  }
  const json& est = out["estimators"];
  if (est.contains("cnn") && est["cnn"].contains("ms_per_scan_median") && est.contains("forest") &&
      est["forest"].contains("ms_per_scan_median")) {
    out["forest_over_cnn_time_ratio"] =
        est["forest"]["ms_per_scan_median"].get<double>() / est["cnn"]["ms_per_scan_median"].get<double>();
  }
  if (as_json) {
    std::cout << out.dump(2) << "\n";
    return 0;
  }
  for (const auto& [name, v] : est.items()) {
    if (!v.contains("ms_per_scan_median")) {
      std::printf("%-14s skipped: %s\n", name.c_str(), v["skipped"].get<std::string>().c_str());
      continue;
    }
    const json& st = v["stages_ms_median"];
    std::printf("%-14s %7.1f ms  (image+modalities %.1f, motion %.1f, features %.1f, inference %.1f, back %.1f)\n",
                name.c_str(), v["ms_per_scan_median"].get<double>(), st["range_image_and_modalities"].get<double>(),
                st["motion_prior"].get<double>(), st["features"].get<double>(), st["inference"].get<double>(),
                st["back_projection"].get<double>());
  }
  return 0;
}

}  // namespace
}  // namespace mapserver

namespace {

// --ray-tracing of a subcommand: one of mapping::RayTracingNames().
void AddRayTracingOption(CLI::App* command, std::string* value, const std::string& help) {
  command->add_option("--ray-tracing", *value, help)
      ->check(CLI::IsMember(mapserver::mapping::RayTracingNames()))
      ->capture_default_str();
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"mapbench: benchmarks of the map server's engine against peers run in the same process"};
  app.require_subcommand(1);
  app.fallthrough();
  bool as_json = false;
  app.add_flag("--json", as_json, "Print the results as JSON");
  const std::string data = mapserver::DefaultDataDir();

  auto* integ = app.add_subcommand("integrate", "ms per scan and bytes per cell for one real scan vs OctoMap");
  std::string scan_path = data + "/kitti00-semantic-mini/velodyne/000000.bin";
  std::string labels_path = data + "/kitti00-semantic-mini/labels/000000.label";
  std::vector<double> resolutions{0.2, 0.1};
  double max_range = 80.0;
  int repeat = 3, octomap_repeat = 1;
  integ->add_option("--scan", scan_path, "KITTI velodyne .bin scan")->capture_default_str();
  integ->add_option("--labels", labels_path, "SemanticKITTI .label for per-point types (optional)")->capture_default_str();
  integ->add_option("--resolutions", resolutions, "Voxel sizes [m]")->delimiter(',')->capture_default_str();
  integ->add_option("--max-range", max_range, "Max range [m]")->capture_default_str();
  integ->add_option("--repeat", repeat, "Runs of ours per setting (median)")->check(CLI::PositiveNumber)->capture_default_str();
  integ->add_option("--octomap-repeat", octomap_repeat, "Runs of OctoMap per setting (median)")->check(CLI::PositiveNumber)->capture_default_str();
  std::string integ_tracing = "every_ray";
  AddRayTracingOption(integ, &integ_tracing, "every_ray or end_cell (map_config.h)");

  auto* soak = app.add_subcommand("soak", "bytes per cell while the real frames are integrated thousands of times");
  int scans = 10000;
  double soak_res = 0.2;
  soak->add_option("--scans", scans, "Scans to integrate")->check(CLI::PositiveNumber)->capture_default_str();
  soak->add_option("--resolution", soak_res, "Voxel size [m]")->capture_default_str();
  std::string data_dir = data;
  soak->add_option("--data-dir", data_dir, "Shared data folder")->capture_default_str();
  std::string soak_tracing = "every_ray";
  AddRayTracingOption(soak, &soak_tracing, "every_ray or end_cell (map_config.h)");

  auto* dyn = app.add_subcommand("dynamics", "ms per scan by stage of every dynamics estimator on a real scan");
  int dyn_repeat = 5;
  std::string dyn_data = data;
  dyn->add_option("--repeat", dyn_repeat, "Timed runs (median)")->check(CLI::PositiveNumber)->capture_default_str();
  dyn->add_option("--data-dir", dyn_data, "Shared data folder")->capture_default_str();

  auto* fleet = app.add_subcommand("fleet", "N robots replaying real frames concurrently over loopback gRPC");
  mapserver::bench::FleetBenchOptions fleet_options;
  fleet_options.data_dir = data;
  fleet->add_option("--robots", fleet_options.robots, "Robot counts to run")->delimiter(',')->capture_default_str();
  fleet->add_option("--frames", fleet_options.frames_per_robot, "Frames per robot (the sequence loops)")
      ->check(CLI::PositiveNumber)->capture_default_str();
  fleet->add_option("--rate", fleet_options.rate, "Replay speed: 1 = real time (10 Hz)")
      ->check(CLI::PositiveNumber)->capture_default_str();
  fleet->add_option("--estimator", fleet_options.estimator, "dynamics.estimator of the server")->capture_default_str();
  fleet->add_flag("--estimate-on-client", fleet_options.estimate_on_client,
                  "The robots send probabilities estimated on their side (same estimator, before the timed run)");
  fleet->add_flag("--poses-withheld", fleet_options.poses_withheld,
                  "Only each loop's first frame has its pose: the server localizes the robots in the map");
  fleet->add_option("--model-dir", fleet_options.model_dir, "dynamics.model_dir of the server (default: the committed models)");
  fleet->add_option("--cnn-output-block-in-cpp", fleet_options.cnn_output_block_in_cpp,
                    "dynamics.cnn_output_block_in_cpp of the server (false: every CNN layer in OpenCV)")
      ->capture_default_str();
  fleet->add_option("--flush-interval", fleet_options.flush_interval_s, "storage.flush_interval_s of the server [s]")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  fleet->add_option("--workers", fleet_options.workers, "pipeline.workers of the server")
      ->check(CLI::Range(1, 64))->capture_default_str();
  fleet->add_option("--estimate-workers", fleet_options.estimate_workers,
                    "pipeline.estimate_workers of the server (0 = one per core)")
      ->check(CLI::Range(0, 64))->capture_default_str();
  fleet->add_option("--pipeline-nice", fleet_options.pipeline_nice, "pipeline.nice of the server")
      ->check(CLI::Range(0, 19))->capture_default_str();
  fleet->add_option("--storage-engine", fleet_options.storage_engine,
                    "storage.engine of the server: rocksdb, or jetstream (a nats-server started for the run)")
      ->check(CLI::IsMember({"rocksdb", "jetstream"}))
      ->capture_default_str();
  fleet->add_option("--data-dir", fleet_options.data_dir, "Shared data folder")->capture_default_str();
  fleet->add_option("--beams", fleet_options.beams,
                    "Beams of the robots' sensor: 64 (the real scans), 32 or 16 (DERIVED by keeping every 2nd / 4th "
                    "ring; the server's range image gets one row per beam)")
      ->capture_default_str();
  AddRayTracingOption(fleet, &fleet_options.ray_tracing, "maps.ray_tracing of the server");

  auto* scaleout = app.add_subcommand("scaleout", "2 maps on 1 node pinned to one core vs 2 nodes on a core each (cluster mode)");
  mapserver::bench::ScaleOutBenchOptions scaleout_options;
  scaleout_options.data_dir = data;
  scaleout->add_option("--frames", scaleout_options.frames_per_map, "Frames per map (one robot each)")
      ->check(CLI::PositiveNumber)->capture_default_str();
  scaleout->add_option("--rate", scaleout_options.rate, "Replay speed of each robot: 1 = real time (10 Hz)")
      ->check(CLI::PositiveNumber)->capture_default_str();
  scaleout->add_option("--estimator", scaleout_options.estimator, "dynamics.estimator of the nodes")->capture_default_str();
  scaleout->add_option("--nats-servers", scaleout_options.nats_servers, "1, or 3 clustered (3 replicas)")
      ->check(CLI::IsMember({1, 3}))->capture_default_str();
  scaleout->add_option("--flush-interval", scaleout_options.flush_interval_s, "storage.flush_interval_s of the nodes [s]")
      ->check(CLI::PositiveNumber)->capture_default_str();
  scaleout->add_option("--refresh-interval", scaleout_options.refresh_interval_s,
                       "storage.cluster_refresh_interval_s of the nodes [s]")
      ->check(CLI::PositiveNumber)->capture_default_str();
  scaleout->add_option("--data-dir", scaleout_options.data_dir, "Shared data folder")->capture_default_str();

  auto* changes = app.add_subcommand("changes", "Bytes per scan of each change-stream form (HTTP and gRPC)");
  mapserver::bench::ChangesBenchOptions changes_options;
  changes_options.data_dir = data;
  changes->add_option("--frames", changes_options.frames, "Real frames of kitti-tracking-0000 replayed")
      ->check(CLI::Range(1, 100))->capture_default_str();
  changes->add_option("--estimator", changes_options.estimator, "dynamics.estimator of the server")->capture_default_str();
  changes->add_option("--data-dir", changes_options.data_dir, "Shared data folder")->capture_default_str();

  auto* frames = app.add_subcommand("frames", "Bytes and encode/decode ms per real frame of each point encoding");
  mapserver::bench::FramesBenchOptions frames_options;
  frames_options.data_dir = data;
  frames->add_option("--frames", frames_options.frames, "Real frames of kitti-tracking-0000")
      ->check(CLI::Range(1, 100))->capture_default_str();
  frames->add_option("--zstd-levels", frames_options.zstd_levels, "zstd levels measured")
      ->delimiter(',')->check(CLI::Range(1, 19))->capture_default_str();
  frames->add_option("--data-dir", frames_options.data_dir, "Shared data folder")->capture_default_str();

  auto* city = app.add_subcommand("city", "A map several times maps.memory_budget_bytes: RSS, cold queries, same map");
  mapserver::bench::CityBenchOptions city_options;
  city_options.data_dir = data;
  city->add_option("--laps", city_options.laps, "Copies of the real drive laid end to end")
      ->check(CLI::Range(1, 1000))->capture_default_str();
  city->add_option("--frames", city_options.frames_per_lap, "Real frames of kitti-tracking-0000 per lap")
      ->check(CLI::Range(1, 100))->capture_default_str();
  city->add_option("--lap-offset-m", city_options.lap_offset_m, "East shift from lap to lap [m]")->capture_default_str();
  city->add_option("--budget-mb", city_options.budget_mb, "maps.memory_budget_bytes of the bounded run [MiB]")
      ->check(CLI::Range(1, 1 << 20))->capture_default_str();
  city->add_option("--queries", city_options.queries, "Region queries of each kind")
      ->check(CLI::Range(1, 100000))->capture_default_str();
  city->add_option("--flush-interval-s", city_options.flush_interval_s, "storage.flush_interval_s")
      ->check(CLI::Range(0.01, 3600.0))->capture_default_str();
  city->add_option("--data-dir", city_options.data_dir, "Shared data folder")->capture_default_str();

  CLI11_PARSE(app, argc, argv);
  if (*city) return mapserver::bench::RunCityBench(city_options, as_json);
  if (*frames) return mapserver::bench::RunFramesBench(frames_options, as_json);
  if (*fleet) return mapserver::bench::RunFleetBench(fleet_options, as_json);
  if (*scaleout) return mapserver::bench::RunScaleOutBench(scaleout_options, as_json);
  if (*changes) return mapserver::bench::RunChangesBench(changes_options, as_json);
  if (*dyn) return mapserver::Dynamics(dyn_data, dyn_repeat, as_json);
  if (*integ) {
    return mapserver::Integrate(scan_path, labels_path, resolutions, max_range, repeat, octomap_repeat,
                                *mapserver::mapping::ParseRayTracing(integ_tracing), as_json);
  }
  return mapserver::Soak(data_dir, scans, soak_res, *mapserver::mapping::ParseRayTracing(soak_tracing),
                         as_json);
}
