// mapeval: thesis-style evaluations of the mapping engine, printed as JSON with --json.
//
//   mapeval breakpoints [--quick] [--mode both|types|types+miss] [--source NAME] --json
//       ch. 7.4.3: break point protocol on pools of real labelled kitti-tracking-0000 points
//   mapeval dynamics [--quick] [--methods ...] [--compare DIR] [--png-dir DIR] --json
//       the dynamics estimators on held-out real labelled scans: IoU, confusion, PR / EER, ms per scan
//   mapeval osm [--quick] [--runs N] [--png-dir DIR] --json
//       ch. 3.5: OSM localization (ours, Dist2Street, chamfer) on the real KITTI drive 0028
//   mapeval actuality [--scene kitti|synthetic] [--scans N] [--p0 P] [--remove-ground auto|on|off] --json
//       ch. 7.4.5.1 actuality, ch. 7.4.5.2 / Fig. 7.14 static map, ch. 6.4 dynamic cells removed;
//       on the synthetic street also the break delays of the cars that park / leave
//
// Until the dynamics estimator lands, per-point probabilities come from a measurement source
// derived from the labels (tests/eval/dynamics_source.h); every output names it.
#include <CLI/CLI.hpp>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <iostream>
#include <nlohmann/json.hpp>
#include <optional>
#include <string>
#include <vector>

#include "tests/eval/actuality.h"
#include "tests/eval/breakpoint_protocol.h"
#include "tests/eval/dynamics_command.h"
#include "tests/eval/dynamics_source.h"
#include "tests/eval/synthetic_export.h"
#include "tests/eval/eval_scans.h"
#include "tests/eval/lidar_odometry_command.h"
#include "tests/eval/localize_command.h"
#include "tests/eval/osm_command.h"
#include "tests/eval/synthetic_scene.h"

namespace mapserver::eval {
namespace {

using nlohmann::json;
using Clock = std::chrono::steady_clock;

std::string DefaultDataDir() {
  if (const char* d = std::getenv("MAPSERVER_DATA_DIR"); d != nullptr && *d != '\0') return d;
  return MAPSERVER_DEFAULT_DATA_DIR;
}

double SecondsSince(Clock::time_point t0) {
  return std::chrono::duration<double>(Clock::now() - t0).count();
}

int Fail(const Status& s) {
  std::cerr << "mapeval: " << s.ToString() << "\n";
  return 1;
}

struct CommonOptions {
  std::string data_dir = DefaultDataDir();
  // The KITTI tracking folder (or labelled raw drive) of --scene kitti; empty:
  // <data_dir>/kitti-tracking-0000.
  std::string scans_dir;
  std::string scene = "kitti";
  std::string source = kNoisyLabelsName;
  NoisyLabelOptions noise;
  std::string remove_ground = "auto";  // auto: on for kitti (as the thesis), off for synthetic
  double ground_z_m = -1.5;
  double box_grow_m = 0.0;
  int threads = 2;
};

bool GroundRemoved(const CommonOptions& c) {
  if (c.remove_ground == "on") return true;
  if (c.remove_ground == "off") return false;
  return c.scene == "kitti";
}

// Drops points below ground_z_m in the sensor frame (the synthetic scene's ground removal).
void RemoveGround(LabelledScan& s, double ground_z_m) {
  size_t kept = 0;
  for (size_t i = 0; i < s.points_sensor.size(); ++i) {
    if (static_cast<double>(s.points_sensor[i].z) < ground_z_m) continue;
    s.points_sensor[kept] = s.points_sensor[i];
    s.truth[kept] = s.truth[i];
    s.labelled[kept] = s.labelled[i];
    if (!s.object.empty()) s.object[kept] = s.object[i];
    ++kept;
  }
  s.ground_points_removed += s.points_sensor.size() - kept;
  s.points_sensor.resize(kept);
  s.truth.resize(kept);
  s.labelled.resize(kept);
  if (!s.object.empty()) s.object.resize(kept);
}

// Loads the scene's scans with probabilities; `scene_json` describes what was loaded.
StatusOr<std::vector<LabelledScan>> LoadScene(const CommonOptions& c, int kitti_stride,
                                              const DynamicsSource& source, json* scene_json) {
  const bool remove = GroundRemoved(c);
  std::vector<LabelledScan> scans;
  if (c.scene == "kitti") {
    KittiLoadOptions lo;
    lo.stride = kitti_stride;
    lo.remove_ground = remove;
    lo.ground_z_m = c.ground_z_m;
    lo.box_grow_m = c.box_grow_m;
    lo.threads = c.threads;
    KittiSequenceInfo info;
    const bool shared = c.scans_dir.empty();
    const std::string dir = shared ? c.data_dir + "/kitti-tracking-0000" : c.scans_dir;
    StatusOr<std::vector<LabelledScan>> loaded = LoadKittiTracking(dir, lo, &info);
    if (!loaded.ok()) return Status(loaded.status().code(), "--scans-dir: " + loaded.status().message());
    scans = std::move(*loaded);
    const std::array<size_t, kNumDynamicTypes> labelled = CountLabelled(scans);
    if (labelled[0] + labelled[1] + labelled[2] == 0) {
      return InvalidArgumentError("--scans-dir: " + dir + " has no labelled points (no label_02/SSSS.txt track "
                                  "labels): the measurement sources, the ground-truth map and P0 all come from "
                                  "the labels; give a labelled KITTI tracking folder");
    }
    *scene_json = {{"name", shared ? "kitti-tracking-0000 (real KITTI raw 2011_09_26_drive_0005, OXTS poses)"
                                   : dir + " (KITTI tracking layout or raw drive, OXTS poses)"},
                   {"frames", {info.frames.front(), info.frames.back()}},
                   {"scans", scans.size()},
                   {"stride", kitti_stride},
                   {"tracks", info.tracks},
                   {"moving_tracks", info.moving_tracks},
                   {"labels", "tracking boxes (readers::LabelTrackingFrame); labelled = in the camera view and "
                              "not DontCare; other points are treated as static but not counted as labelled"},
                   {"box_grow_m", c.box_grow_m}};
  } else if (c.scene == "synthetic") {
    SyntheticStreet street;
    scans = street.MakeSequence();
    if (remove) {
      for (LabelledScan& s : scans) RemoveGround(s, c.ground_z_m);
    }
    const SyntheticSensor& sensor = street.options().sensor;
    *scene_json = {{"name", "synthetic-street (SYNTHETIC: ray-cast scene, not real data)"},
                   {"scans", scans.size()},
                   {"sensor", {{"beams", sensor.beams},
                               {"elevation_deg", {sensor.elevation_min_deg, sensor.elevation_max_deg}},
                               {"azimuth_steps", sensor.azimuth_steps},
                               {"max_range_m", sensor.max_range_m},
                               {"height_m", sensor.height_m}}},
                   {"events", {{"car_a_arrives_moving_from_scan", kCarArrivesScan},
                               {"car_a_parks_at_scan", kCarParksScan},
                               {"car_b_leaves_at_scan", kCarLeavesScan},
                               {"pedestrians_cross_scans", {kPedestriansStartScan, kPedestriansEndScan}},
                               {"sensor_stops_at_scan", kSensorStopsScan}}}};
  } else {
    return InvalidArgumentError("--scene: expected kitti or synthetic, got " + c.scene);
  }
  size_t removed = 0, points = 0;
  for (const LabelledScan& s : scans) {
    removed += s.ground_points_removed;
    points += s.points_sensor.size();
  }
  (*scene_json)["ground_removal"] = {{"on", remove},
                                     {"rule", "points with z < ground_z_m in the sensor frame are dropped"},
                                     {"ground_z_m", c.ground_z_m},
                                     {"points_removed", removed},
                                     {"points_kept", points}};
  const auto counts = CountLabelled(scans);
  (*scene_json)["labelled_points"] = {{"static", counts[0]}, {"movable", counts[1]}, {"moving", counts[2]}};
  ApplySource(source, scans);
  return scans;
}

json SourceJson(const DynamicsSource& source, const CommonOptions& c) {
  json j = {{"name", source.Name()}};
  if (source.Name() == kNoisyLabelsName) {
    j["accuracy"] = c.noise.accuracy;
    j["concentration_argmax"] = c.noise.concentration_argmax;
    j["concentration_other"] = c.noise.concentration_other;
    j["seed"] = c.noise.seed;
  }
  return j;
}

void PrintTable(const char* title, const json& t) {
  std::printf("  %s (score %.3f)\n", title, t["score"].get<double>());
  const char* names[] = {"static", "movable", "moving"};
  for (size_t a = 0; a < 3; ++a) {
    std::printf("    %-8s", names[a]);
    for (size_t b = 0; b < 3; ++b) {
      const json& v = t["table"]["r"][a][b];
      if (v.is_null()) {
        std::printf("   -  ");
      } else {
        std::printf(" %.3f", v.get<double>());
      }
    }
    std::printf("\n");
  }
}

int Breakpoints(CommonOptions c, bool quick, const std::string& mode, BreakpointsOptions bo,
                bool as_json) {
  const auto t0 = Clock::now();
  StatusOr<std::unique_ptr<DynamicsSource>> source = MakeDynamicsSource(c.source, c.noise);
  if (!source.ok()) return Fail(source.status());
  const int stride = quick && c.scene == "kitti" ? 10 : 1;
  json scene;
  StatusOr<std::vector<LabelledScan>> scans = LoadScene(c, stride, **source, &scene);
  if (!scans.ok()) return Fail(scans.status());
  const double load_s = SecondsSince(t0);
  if (quick) {
    bo.train_per_type = 2000;
    bo.test_per_type = 1000;
    bo.test_stream_length = 3000;
    bo.restarts = 10;
    bo.linear_scan_steps = 20;
  }
  // Split as the brief of the protocol: the first 70 % of the scans train (70 of kitti's 100).
  bo.train_scans = scans->size() * 7 / 10;
  bo.threads = c.threads;
  bo.modes.clear();
  if (mode == "types" || mode == "both") bo.modes.push_back(PoolMode::kTypes);
  if (mode == "types+miss" || mode == "both") bo.modes.push_back(PoolMode::kTypesAndMiss);
  StatusOr<json> result = RunBreakpoints(*scans, bo);
  if (!result.ok()) return Fail(result.status());
  json out = {{"command", "breakpoints"},
              {"thesis", "ch. 7.4.3 (Tables 7.2, 7.3), ch. 7.4.3.1 (P0 search, Fig. 7.7)"},
              {"measurement_source", (*source)->Description()},
              {"measurement_source_options", SourceJson(**source, c)},
              {"scene", scene},
              {"quick", quick},
              {"split", {{"train_scans", bo.train_scans}, {"test_scans", scans->size() - bo.train_scans}}},
              {"protocol", {{"segment_length", {5, 40}},
                            {"tolerance_tau", bo.protocol.tolerance},
                            {"detector", "BoundedSegment"},
                            {"window", bo.protocol.window_capacity},
                            {"restarts", bo.restarts},
                            {"stable_iterations", bo.stable_iterations},
                            {"seed", bo.seed}}},
              {"modes_note", {{"types", "histograms (p_static, p_movable, p_moving, 0) as ch. 7.4.3"},
                              {"types+miss", "each hit as the map merges it, eta(p, eps_m), eps_m = " +
                                                 std::to_string(bo.measurement.eps_miss) +
                                                 "; misses are not part of the 3-label protocol"}}}};
  out.update(*result);
  out["runtime_s"] = {{"load", load_s}, {"total", SecondsSince(t0)}};
  if (as_json) {
    std::cout << out.dump(2) << "\n";
    return 0;
  }
  std::printf("mapeval breakpoints: measurement source %s\n", (*source)->Description().c_str());
  for (auto& [mode_name, m] : out["modes"].items()) {
    for (const char* data : {"all_data", "filtered"}) {
      const json& v = m[data];
      std::printf("%s / %s: learned P0 %.3f (train score %.3f)\n", mode_name.c_str(), data,
                  v["learned_p0"]["p0"].get<double>(), v["learned_p0"]["train_score"].get<double>());
      PrintTable("entropy, mean of entropies (eq. 7.6 as printed)", v["test"]["entropy_mean_of_entropies"]);
      PrintTable("entropy of the mean", v["test"]["entropy_of_mean"]);
      PrintTable("probabilistic, learned P0", v["test"]["probabilistic"]);
    }
  }
  std::printf("%.1f s\n", SecondsSince(t0));
  return 0;
}

int Actuality(CommonOptions c, int num_scans, std::optional<double> p0_arg, ActualityOptions ao,
              bool as_json) {
  const auto t0 = Clock::now();
  StatusOr<std::unique_ptr<DynamicsSource>> source = MakeDynamicsSource(c.source, c.noise);
  if (!source.ok()) return Fail(source.status());
  json scene;
  StatusOr<std::vector<LabelledScan>> scans = LoadScene(c, 1, **source, &scene);
  if (!scans.ok()) return Fail(scans.status());
  const double load_s = SecondsSince(t0);

  json p0_json;
  if (p0_arg) {
    ao.p0 = static_cast<float>(*p0_arg);
    p0_json = {{"p0", ao.p0}, {"from", "--p0"}};
  } else {
    // The P0 of `mapeval breakpoints` on the same data: types+miss, all data, first 70 % train.
    const auto tl = Clock::now();
    BreakpointsOptions bo;
    bo.train_scans = scans->size() * 7 / 10;
    StatusOr<LearnedP0> learned = LearnMappingP0(*scans, bo);
    if (!learned.ok()) return Fail(learned.status());
    ao.p0 = static_cast<float>(learned->p0);
    p0_json = {{"p0", ao.p0},
               {"train_score", learned->train_score},
               {"from", "learned in-process as `mapeval breakpoints` (mode types+miss, all data, first " +
                            std::to_string(bo.train_scans) + " scans, 100 restarts)"},
               {"seconds", SecondsSince(tl)}};
  }
  const size_t use = num_scans > 0 ? std::min<size_t>(static_cast<size_t>(num_scans), scans->size()) : scans->size();
  if (c.scene == "synthetic") {
    ao.tracked = {{"car_a_parked_at_20", kCarArrivingObject, kCarParksScan, static_cast<int>(use),
                   kCarParksScan, false},
                  {"car_b_left_at_40", kCarLeavingObject, 1, kCarLeavesScan - 1, kCarLeavesScan, true}};
  }
  StatusOr<ActualityResult> r = RunActuality(std::span<const LabelledScan>(scans->data(), use), ao);
  if (!r.ok()) return Fail(r.status());
  json out = {{"command", "actuality"},
              {"thesis", "ch. 7.4.5.1 (Fig. 7.12, 7.15), ch. 7.4.5.2 (Fig. 7.14), ch. 6.4"},
              {"measurement_source", (*source)->Description()},
              {"measurement_source_options", SourceJson(**source, c)},
              {"scene", scene},
              {"scans_mapped", use},
              {"config", {{"voxel_size_m", ao.map.voxel_size_m},
                          {"max_range_m", ao.map.max_range_m},
                          {"min_range_m", ao.map.min_range_m},
                          {"reflectance", "histogram (1 - p(miss), eq. 7.14)"},
                          {"merge", "mean"},
                          {"eps_hit", ao.map.measurement.eps_hit},
                          {"eps_miss", ao.map.measurement.eps_miss},
                          {"break_window", ao.map.break_window},
                          {"ray_tracing", mapping::RayTracingName(ao.map.ray_tracing)},
                          {"entropy_reading", ao.entropy_method == mapping::BreakMethod::kEntropyOfMean
                                                  ? "entropy of the mean (default)"
                                                  : "mean of entropies (eq. 7.6 as printed)"},
                          {"probabilistic_p0", p0_json}}}};
  out.update(r->json);
  out["runtime"]["load_seconds"] = load_s;
  out["runtime"]["total_seconds"] = SecondsSince(t0);
  if (as_json) {
    std::cout << out.dump(2) << "\n";
    return 0;
  }
  std::printf("mapeval actuality (%s): measurement source %s, P0 %.3f\n", c.scene.c_str(),
              (*source)->Description().c_str(), static_cast<double>(ao.p0));
  for (auto& [name, m] : out["actuality"]["methods"].items()) {
    std::printf("  %-14s occupied %.4f free %.4f   fig7.14 %.4f\n", name.c_str(),
                m["occupied_mean"].get<double>(), m["free_mean"].get<double>(),
                out["fig7_14_static_map"]["methods"][name]["occupied_mean"].get<double>());
  }
  const json& ch = out["ch6_4_dynamic_cells_removed"];
  std::printf("  ch. 6.4 removed: source %.4f, all static %.4f (%zu dynamic cells)\n",
              ch["with_measurement_source"]["removed"].get<double>(),
              ch["all_points_static"]["removed"].get<double>(), ch["dynamic_cells"].get<size_t>());
  if (out.contains("break_delays")) {
    for (const json& g : out["break_delays"]) {
      std::printf("  %s %s: detected within %d: %.3f, mean delay %.2f scans\n", g["method"].get<std::string>().c_str(),
                  g["object"].get<std::string>().c_str(), g["within_scans"].get<int>(),
                  g["fraction_break_detected_within"].get<double>(), g["mean_detection_delay_scans"].get<double>());
    }
  }
  std::printf("  %.1f s\n", SecondsSince(t0));
  return 0;
}

void AddCommon(CLI::App* cmd, CommonOptions& c) {
  cmd->add_option("--data-dir", c.data_dir, "Shared data folder")->capture_default_str();
  cmd->add_option("--scans-dir", c.scans_dir,
                  "--scene kitti: a labelled KITTI tracking folder or raw drive (default: "
                  "<data-dir>/kitti-tracking-0000)");
  cmd->add_option("--scene", c.scene, "kitti (real kitti-tracking-0000) or synthetic (ray-cast street)")
      ->check(CLI::IsMember({"kitti", "synthetic"}))
      ->capture_default_str();
  cmd->add_option("--source", c.source, "Measurement source: synthetic-noisy-labels or oracle-labels")
      ->check(CLI::IsMember({std::string(kNoisyLabelsName), std::string(kOracleLabelsName)}))
      ->capture_default_str();
  cmd->add_option("--accuracy", c.noise.accuracy, "Noisy labels: probability that the argmax is the label")
      ->check(CLI::Range(0.0, 1.0))
      ->capture_default_str();
  cmd->add_option("--noise-seed", c.noise.seed, "Noisy labels: seed")->capture_default_str();
  cmd->add_option("--remove-ground", c.remove_ground, "Drop points below --ground-z (sensor frame): auto = on for kitti, off for synthetic")
      ->check(CLI::IsMember({"auto", "on", "off"}))
      ->capture_default_str();
  cmd->add_option("--ground-z", c.ground_z_m, "Ground removal height in the sensor frame [m]")->capture_default_str();
  cmd->add_option("--box-grow", c.box_grow_m, "Grow label boxes by this length/width [m]")->capture_default_str();
  cmd->add_option("--threads", c.threads, "Worker threads")->check(CLI::Range(1, 64))->capture_default_str();
}

}  // namespace
}  // namespace mapserver::eval

int main(int argc, char** argv) {
  using namespace mapserver::eval;
  CLI::App app{"mapeval: thesis-style evaluations of the map server's mapping engine"};
  app.require_subcommand(1);
  app.fallthrough();
  bool as_json = false;
  app.add_flag("--json", as_json, "Print the results as JSON");

  CommonOptions bp_common;
  bool quick = false;
  std::string mode = "both";
  BreakpointsOptions bo;
  auto* bp = app.add_subcommand("breakpoints", "ch. 7.4.3 break point protocol on real labelled points");
  AddCommon(bp, bp_common);
  bp->add_flag("--quick", quick, "Small pools, few restarts, every 10th scan (a few seconds)");
  bp->add_option("--mode", mode, "Protocol histograms: types, types+miss (eta with eps_m) or both")
      ->check(CLI::IsMember({"types", "types+miss", "both"}))
      ->capture_default_str();
  bp->add_option("--train-per-type", bo.train_per_type, "Training measurements per type")->capture_default_str();
  bp->add_option("--test-per-type", bo.test_per_type, "Test measurements per type")->capture_default_str();
  bp->add_option("--restarts", bo.restarts, "P0 search restarts")->check(CLI::PositiveNumber)->capture_default_str();
  bp->add_option("--seed", bo.seed, "Seed of pools, streams and the P0 search")->capture_default_str();

  CommonOptions ac_common;
  int scans = 0;
  double p0 = -1.0;  // < 0: learn in-process
  ActualityOptions ao;
  bool all_points_fig714 = false;
  auto* ac = app.add_subcommand("actuality", "ch. 7.4.5.1 actuality, Fig. 7.14, ch. 6.4 (and break delays on --scene synthetic)");
  AddCommon(ac, ac_common);
  ac->add_option("--scans", scans, "Scans to map (0: all)")->check(CLI::NonNegativeNumber)->capture_default_str();
  ac->add_option("--p0", p0, "P0 of the probabilistic method (default: learned in-process like breakpoints)")
      ->check(CLI::Range(0.0, 1.0));
  ac->add_option("--gt-radius", ao.gt_radius_m, "Compare ground truth cells within this distance of the sensor [m]")
      ->check(CLI::PositiveNumber)
      ->capture_default_str();
  ac->add_option("--voxel", ao.map.voxel_size_m, "Voxel size [m]")->capture_default_str();
  ac->add_option("--max-range", ao.map.max_range_m, "Max range [m]")->capture_default_str();
  std::string ray_tracing = "every_ray";
  ac->add_option("--ray-tracing", ray_tracing,
                 "every_ray or end_cell (map_config.h); the ground truth map is always every_ray")
      ->check(CLI::IsMember(mapserver::mapping::RayTracingNames()))
      ->capture_default_str();
  ac->add_flag("--fig714-all-points", all_points_fig714, "Fig. 7.14 against the maps of all points (default: maps of the labelled points, as the thesis)");
  ac->add_flag("--progress", ao.progress, "A line per scan on stderr");

  DynamicsCommandOptions dyn;
  dyn.data_dir = DefaultDataDir();
  auto* dy = app.add_subcommand("dynamics", "dynamics estimators on held-out real labelled scans (ch. 4.4, 5.4, 7.4.2)");
  dy->add_option("--data-dir", dyn.data_dir, "Shared data folder")->capture_default_str();
  dy->add_option("--model-dir", dyn.model_dir, "Trained models (default: the committed models/dynamics)");
  dy->add_option("--compare", dyn.compare_dir, "Folder with boosting_2class.yml.gz / svm_2class.yml.gz (Fig. 4.9)");
  dy->add_option("--png-dir", dyn.png_dir, "Where the PR-curve PNGs are written")->capture_default_str();
  dy->add_option("--methods", dyn.methods, "Estimators (default: all whose models exist)");
  dy->add_flag("--quick", dyn.quick, "Tracking test scans 70..79 only");
  dy->add_option("--beams", dyn.beams,
                 "Beam counts to score at: 64 (the real scans), 32, 16 (derived by keeping every 2nd / 4th ring)")
      ->delimiter(',')
      ->capture_default_str();
  dy->add_option("--set", dyn.sets,
                 "A set to score instead of the shared data's: NAME=DIR:FORMAT, FORMAT kitti-tracking, "
                 "semantic-kitti, kitti-object or squeezeseg (repeatable)");
  dy->add_option("--beams-image", dyn.beams_image,
                 "Range image at fewer beams: sensor (one row per beam) or hdl64 (64 rows, some empty)")
      ->capture_default_str();
  dy->add_option("--map-evidence", dyn.map_evidence_model,
                 "Map-evidence fusion model: each method also runs as <method>+map (default: the committed "
                 "models/dynamics/map_evidence.json; none: off)");

  OsmCommandOptions osm;
  osm.data_dir = DefaultDataDir();
  auto* os = app.add_subcommand("osm", "ch. 3.5: OSM localization on the real KITTI drive 0028 (synthetic scans)");
  os->add_option("--data-dir", osm.data_dir, "Shared data folder")->capture_default_str();
  os->add_option("--osm", osm.osm_file,
                 "OSM XML/PBF of the drive's area (default: <data-dir>/osm/OSM_2011_09_30_drive_0028_small.xml)");
  os->add_option("--trajectory", osm.oxts_dir,
                 "The drive's ground truth: a KITTI OXTS folder (timestamps.txt + data/) (default: "
                 "<data-dir>/gps/kitti_raw_oxts/2011_09_30_drive_0028_oxts)");
  os->add_option("--trajectory-format", osm.trajectory_format,
                 "Format of --trajectory: oxts (a KITTI OXTS folder) or csv-enu (t_s,x_east_m,y_north_m,yaw_rad "
                 "with a '# origin: LAT, LON, ALT' line; readers/enu_trajectory_csv.h)")
      ->check(CLI::IsMember({"oxts", "csv-enu"}))
      ->capture_default_str();
  os->add_option("--layer", osm.layer, "Roads of the sensor model's distance field: vehicle, foot or both")
      ->check(CLI::IsMember({"vehicle", "foot", "both"}))
      ->capture_default_str();
  os->add_option("--png-dir", osm.png_dir, "Where the error-over-time PNGs are written")->capture_default_str();
  os->add_option("--runs", osm.runs, "Runs per method and setting")->check(CLI::PositiveNumber)->capture_default_str();
  os->add_option("--threads", osm.threads, "Worker threads")->check(CLI::Range(1, 64))->capture_default_str();
  os->add_option("--max-frames", osm.max_frames, "Use the first N frames (0: all)")->capture_default_str();
  os->add_option("--update-stride", osm.update_stride, "Sensor update every n-th frame")->check(CLI::PositiveNumber);
  os->add_option("--road-coeff", osm.road_coeff, "Sensor model 1/sigma1^2 (default: the filter's)");
  os->add_option("--nonroad-coeff", osm.nonroad_coeff, "Sensor model 1/sigma2^2 (default: the filter's)");
  os->add_option("--max-cells", osm.max_cells, "Cells per update (0: all; default: the filter's)");
  os->add_option("--global-radius", osm.global_radius_m, "Global start radius [m] (default 250)");
  os->add_option("--global-offset", osm.global_offset_m,
                 "Global start: the disc's centre this far from the true first pose [m] (default 0)")
      ->check(CLI::Range(0.0, 100000.0));
  os->add_option("--global-particles", osm.global_particles, "Global start particles (default 20000)");
  os->add_option("--start", osm.start,
                 "Global start: disc (--global-radius around the true first pose, moved by --global-offset) or "
                 "bbox (anywhere in the road network's bounding box)")
      ->check(CLI::IsMember({"disc", "bbox"}))
      ->capture_default_str();
  os->add_option("--kld", osm.kld, "1/0: KLD-sampling of the particle count while not converged (default 1)");
  os->add_option("--init-road-distance", osm.init_road_distance_m,
                 "Global start: particles only this close to a road [m] (0: anywhere; default 20)");
  os->add_option("--cell-budget", osm.cell_budget,
                 "Particles x scan cells per unconverged update (0: no bound; default 512000)");
  os->add_option("--road-aligned", osm.road_aligned_fraction,
                 "Global start: fraction of the particles along the closest road's direction (default 0.8)")
      ->check(CLI::Range(0.0, 1.0));
  os->add_option("--unconverged-update-every", osm.update_every,
                 "Weigh every n-th scan (n times as strongly) until the filter converges (default 2)")
      ->check(CLI::PositiveNumber);
  os->add_option("--synthetic-route", osm.synthetic_route_m,
                 "Instead of --trajectory: a SYNTHETIC route of this length [m] on the --layer roads of --osm")
      ->check(CLI::Range(0.0, 1e6));
  os->add_option("--synthetic-speed", osm.synthetic_speed_mps, "Speed on the synthetic route [m/s] (1.4 foot, 8 vehicle)");
  os->add_option("--synthetic-seed", osm.synthetic_seed, "Which synthetic route (its start and goal)")
      ->capture_default_str();
  os->add_option("--temper", osm.temper, "Likelihood scale while not converged (default: the filter's)");
  os->add_option("--shrink", osm.shrink, "1/0: shrink a converged global filter to the tracking size");
  os->add_flag("!--no-tracking", osm.tracking, "Skip the tracking runs");
  os->add_flag("!--no-offroad", osm.offroad, "Skip the off-road variant");
  os->add_option("--methods", osm.methods, "Methods: ours, dist2street, chamfer")->capture_default_str();
  os->add_option("--error-rates", osm.error_rates, "Classification error rates of the synthetic scans")
      ->capture_default_str();
  os->add_flag("!--no-global", osm.global, "Skip the global localization runs");
  os->add_flag("--quick", osm.quick, "2 runs, 1000 frames, error rates 0 and 0.2 (CI smoke test)");

  LocalizeCommandOptions loc;
  loc.data_dir = DefaultDataDir();
  auto* lz = app.add_subcommand("localize",
                                "Localization in the server's own 3D map: a map from true poses, then the scans "
                                "without poses (odometry with SYNTHETIC drift), tracking and starts with no prior");
  lz->add_option("--data-dir", loc.data_dir, "Shared data folder")->capture_default_str();
  lz->add_option("--set", loc.sets, "A set instead of the shared ones: NAME=DIR:FORMAT as for lidar-odometry (repeatable)");
  lz->add_option("--estimator", loc.estimator, "The map pass's dynamics estimator")->capture_default_str();
  lz->add_option("--tracking-estimator", loc.tracking_estimator,
                 "Track through the server's pipeline with this estimator (its probabilities leave moving "
                 "points out of the registration); default: the pose tracker alone");
  lz->add_flag("--register-before-estimate", loc.register_before_estimate,
               "With --tracking-estimator: register with every point first, then estimate");
  lz->add_option("--map-every", loc.map_every, "Only every n-th frame goes into the map (the others are unseen)")
      ->check(CLI::Range(1, 100))
      ->capture_default_str();
  lz->add_option("--stages", loc.stages_m, "Registration: correspondence distances, coarse to fine [m]");
  lz->add_option("--registration-voxel", loc.registration_voxel_m, "Registration: the scan voxelised at [m]");
  lz->add_option("--max-iterations", loc.max_iterations, "Registration: ICP iterations per stage");
  lz->add_flag("!--no-deskew", loc.deskew, "Leave the scans' sweeps uncompensated");
  lz->add_option("--max-frames", loc.max_frames, "Use the first N frames of each set (0: all)")->capture_default_str();
  lz->add_option("--drift-scale", loc.drift_scale_error, "SYNTHETIC odometry drift: scale error")->capture_default_str();
  lz->add_option("--drift-yaw", loc.drift_yaw_deg_per_100m, "SYNTHETIC odometry drift: yaw [deg per 100 m]")
      ->capture_default_str();
  lz->add_option("--gnss-offset", loc.gnss_offset_m, "SYNTHETIC GNSS fix offset of the GNSS starts [m]")
      ->check(CLI::Range(0.0, 100.0))
      ->capture_default_str();
  lz->add_option("--starts", loc.starts, "Start frames per prior")->check(CLI::Range(1, 1000))->capture_default_str();
  lz->add_option("--max-start-frames", loc.max_start_frames, "A start not converged after this many frames failed")
      ->check(CLI::Range(1, 10000))
      ->capture_default_str();

  LidarOdometryCommandOptions lodo;
  lodo.data_dir = DefaultDataDir();
  auto* lo = app.add_subcommand("lidar-odometry",
                                "LiDAR odometry (scan-to-local-map ICP) on real scans against their ground truth");
  lo->add_option("--data-dir", lodo.data_dir, "Shared data folder")->capture_default_str();
  lo->add_option("--set", lodo.sets,
                 "A set instead of the shared kitti-tracking-0000 and kitti00-semantic-mini: NAME=DIR:FORMAT, FORMAT "
                 "kitti-tracking (or a raw drive) or kitti-odometry (repeatable)");
  lo->add_option("--voxel", lodo.voxel_m, "Local map voxel [m] (scans are registered at 1.5 times it)")
      ->check(CLI::Range(0.1, 10.0))
      ->capture_default_str();
  lo->add_option("--max-range", lodo.max_range_m, "Points farther than this are dropped [m]")
      ->check(CLI::Range(5.0, 300.0))
      ->capture_default_str();
  lo->add_flag("--deskew", lodo.deskew, "Compensate each scan for its sweep with the last motion");
  lo->add_option("--first-scan", lodo.first_scan, "Start the odometry at this scan of each set")->capture_default_str();
  lo->add_option("--num-scans", lodo.num_scans, "Scans from --first-scan on (0: to the end)")->capture_default_str();
  lo->add_option("--drift-scale", lodo.drift_scale_error, "SYNTHETIC drift of the chained baseline: scale error")
      ->capture_default_str();
  lo->add_option("--drift-yaw", lodo.drift_yaw_deg_per_100m, "SYNTHETIC drift of the chained baseline: deg per 100 m")
      ->capture_default_str();

  std::string synthetic_out;
  int synthetic_scans = 60;
  auto* sy = app.add_subcommand("synthetic-scene",
                                "write the SYNTHETIC street scene as a KITTI odometry folder (for replays and demos)");
  sy->add_option("--out", synthetic_out, "Folder to write (velodyne/, poses.txt, calib.txt, README.txt)")->required();
  sy->add_option("--scans", synthetic_scans, "Number of scans")->check(CLI::Range(1, 1000))->capture_default_str();

  CLI11_PARSE(app, argc, argv);
  if (*sy) {
    SyntheticSceneOptions options;
    options.num_scans = synthetic_scans;
    const mapserver::Status written = WriteSyntheticStreetAsKittiOdometry(SyntheticStreet(options), synthetic_out);
    if (!written.ok()) {
      std::fprintf(stderr, "mapeval synthetic-scene: %s\n", written.ToString().c_str());
      return 1;
    }
    std::printf("mapeval synthetic-scene: %d SYNTHETIC scans written to %s\n", synthetic_scans, synthetic_out.c_str());
    return 0;
  }
  if (*dy) return RunDynamicsCommand(dyn, as_json);
  if (*os) return RunOsmCommand(osm, as_json);
  if (*lo) return RunLidarOdometryCommand(lodo, as_json);
  if (*lz) return RunLocalizeCommand(loc, as_json);
  if (*bp) return Breakpoints(bp_common, quick, mode, bo, as_json);
  ao.threads = ac_common.threads;
  ao.fig714_labelled_only = !all_points_fig714;
  ao.map.ray_tracing = *mapserver::mapping::ParseRayTracing(ray_tracing);
  return Actuality(ac_common, scans, p0 >= 0.0 ? std::optional<double>(p0) : std::nullopt, ao, as_json);
}
