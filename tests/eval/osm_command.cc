#include "tests/eval/osm_command.h"

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <map>
#include <mutex>
#include <numbers>
#include <nlohmann/json.hpp>
#include <thread>

#include "readers/enu_trajectory_csv.h"
#include "readers/kitti_oxts.h"
#include "server/core/localization/osm_import.h"
#include "tests/eval/osm_eval.h"

namespace mapserver::eval {
namespace {

using localization::InitMode;
using localization::LocalizerMethod;
using nlohmann::json;

struct Setting {
  std::string name;  // err0, err10, …, offroad
  double error_rate = 0.0;
  bool offroad = false;
};

struct Job {
  std::string task;  // tracking / global
  Setting setting;
  LocalizerMethod method;
  int run = 0;
};

double Quantile(std::vector<double> v, double q) {
  if (v.empty()) return 0.0;
  std::sort(v.begin(), v.end());
  const double pos = q * static_cast<double>(v.size() - 1);
  const size_t i = static_cast<size_t>(pos);
  const double f = pos - static_cast<double>(i);
  return i + 1 < v.size() ? v[i] * (1.0 - f) + v[i + 1] * f : v[i];
}

double Mean(const std::vector<double>& v) {
  double s = 0.0;
  for (double x : v) s += x;
  return v.empty() ? 0.0 : s / static_cast<double>(v.size());
}

int Fail(const Status& s) {
  std::cerr << "mapeval osm: " << s.ToString() << "\n";
  return 1;
}

}  // namespace

int RunOsmCommand(OsmCommandOptions o, bool as_json) {
  const auto wall0 = std::chrono::steady_clock::now();
  if (o.osm_file.empty()) o.osm_file = o.data_dir + "/osm/OSM_2011_09_30_drive_0028_small.xml";
  if (o.oxts_dir.empty()) o.oxts_dir = o.data_dir + "/gps/kitti_raw_oxts/2011_09_30_drive_0028_oxts";
  if (o.quick) {
    o.runs = std::min(o.runs, 2);
    if (o.max_frames == 0) o.max_frames = 1000;
    o.error_rates = {0.0, 0.2};
  }
  if (o.runs < 1) return Fail(InvalidArgumentError("--runs: must be >= 1"));
  if (o.layer != "vehicle" && o.layer != "foot" && o.layer != "both") {
    return Fail(InvalidArgumentError("--layer: expected vehicle, foot or both, got \"" + o.layer + "\""));
  }
  if (o.start != "disc" && o.start != "bbox") {
    return Fail(InvalidArgumentError("--start: expected disc or bbox, got \"" + o.start + "\""));
  }
  std::error_code input_error;
  if (!std::filesystem::is_regular_file(o.osm_file, input_error)) {
    return Fail(NotFoundError("--osm: " + o.osm_file + " is not a file"));
  }
  const bool synthetic_route = o.synthetic_route_m > 0.0;
  const planning::TravelMode route_mode = o.layer == "foot" ? planning::TravelMode::kFoot : planning::TravelMode::kVehicle;
  if (synthetic_route && o.synthetic_speed_mps < 0.0) {
    o.synthetic_speed_mps = route_mode == planning::TravelMode::kFoot ? 1.4 : 8.0;
  }
  const bool csv = o.trajectory_format == "csv-enu";
  if (synthetic_route) {
    o.oxts_dir.clear();
  } else if (csv ? !std::filesystem::is_regular_file(o.oxts_dir, input_error)
                 : !std::filesystem::is_directory(o.oxts_dir, input_error)) {
    return Fail(NotFoundError("--trajectory: " + o.oxts_dir +
                              (csv ? " is not a file (CSV: t_s,x_east_m,y_north_m,yaw_rad)"
                                   : " is not a folder (KITTI OXTS: timestamps.txt + data/)")));
  }
  while (o.oxts_dir.size() > 1 && o.oxts_dir.back() == '/') o.oxts_dir.pop_back();  // the drive's name is its folder's

  // The map origin: the drive's first OXTS fix, the CSV's georeference, or for a synthetic route
  // the centre of the network (read once in a frame at 0°, 0°; LocalCartesian is exact there too).
  localization::GeoPoint origin;
  if (synthetic_route) {
    StatusOr<localization::GeoProjection> at_zero = localization::GeoProjection::Create({0.0, 0.0, 0.0});
    if (!at_zero.ok()) return Fail(at_zero.status());
    StatusOr<localization::RoadNetwork> first = localization::LoadOsmRoadNetwork(o.osm_file, *at_zero);
    if (!first.ok()) return Fail(first.status());
    if (first->bounds_map.isEmpty()) return Fail(NotFoundError("--osm: " + o.osm_file + " holds no roads"));
    const Eigen::Vector2d c = first->bounds_map.center();
    origin = at_zero->ToGeodetic(Eigen::Vector3d(c.x(), c.y(), 0.0));
    origin.alt_m = 0.0;
  } else if (csv) {
    StatusOr<readers::EnuTrajectory> t = readers::ReadEnuTrajectoryCsv(o.oxts_dir);
    if (!t.ok()) return Fail(Status(t.status().code(), "--trajectory: " + t.status().message()));
    origin = {t->origin_lat_deg, t->origin_lon_deg, t->origin_alt_m};
  } else {
    StatusOr<std::vector<readers::OxtsRecord>> first = readers::ReadKittiOxtsDir(o.oxts_dir);
    if (!first.ok()) return Fail(first.status());
    if (first->empty()) return Fail(InvalidArgumentError(o.oxts_dir + ": no OXTS records"));
    origin = {(*first)[0].lat_deg, (*first)[0].lon_deg, (*first)[0].alt_m};
  }
  StatusOr<localization::GeoProjection> proj = localization::GeoProjection::Create(origin);
  if (!proj.ok()) return Fail(proj.status());
  const auto tl = std::chrono::steady_clock::now();
  StatusOr<localization::RoadNetwork> net = localization::LoadOsmRoadNetwork(o.osm_file, *proj);
  if (!net.ok()) return Fail(net.status());
  const double import_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - tl).count();
  StatusOr<OsmEvalDrive> drive =
      synthetic_route ? SyntheticRouteDrive(net->graph, route_mode, o.synthetic_route_m, o.synthetic_speed_mps,
                                            static_cast<uint64_t>(o.synthetic_seed))
      : csv           ? LoadEnuCsvDrive(o.oxts_dir, o.max_frames)
                      : LoadOxtsDrive(o.oxts_dir, *proj, o.max_frames);
  if (!drive.ok()) return Fail(Status(drive.status().code(), (synthetic_route ? "--synthetic-route: " : "--trajectory: ") +
                                                                drive.status().message()));
  if (synthetic_route && o.max_frames > 0 && drive->t_s.size() > o.max_frames) {
    for (auto* v : {&drive->t_s, &drive->vf_mps, &drive->wz_radps}) v->resize(o.max_frames);
    drive->truth_map.resize(o.max_frames);
  }
  const OsmEvalDrive offroad = OffroadVariant(*drive, o.offroad_offset_m);
  // The field covers the drive plus the global start radius and the scan radius.
  localization::DistanceFieldOptions fo;
  fo.resolution_m = o.field_resolution_m;
  fo.layers = planning::kVehicleLayer;
  if (o.layer == "foot") fo.layers = planning::kFootLayer;
  if (o.layer == "both") fo.layers = planning::kVehicleLayer | planning::kFootLayer;
  for (const OsmEvalDrive* d : std::initializer_list<const OsmEvalDrive*>{&*drive, &offroad}) {
    for (const localization::Pose2d& p : d->truth_map) fo.bounds_map.extend(Eigen::Vector2d(p.x_m, p.y_m));
  }
  fo.margin_m = 300.0;
  // A start anywhere in the network's bounding box: the field covers that box.
  localization::AreaMap start_box;
  if (o.start == "bbox") {
    if (net->bounds_map.isEmpty()) return Fail(NotFoundError("--osm: " + o.osm_file + " holds no roads"));
    start_box = {net->bounds_map.min().x(), net->bounds_map.min().y(), net->bounds_map.max().x(),
                 net->bounds_map.max().y()};
    fo.bounds_map.extend(net->bounds_map);
    fo.margin_m = 50.0;
  }
  const auto tf = std::chrono::steady_clock::now();
  StatusOr<localization::DistanceField> field_or = localization::DistanceField::Build(net->graph, fo);
  if (!field_or.ok()) return Fail(field_or.status());
  const double field_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - tf).count();
  auto field = std::make_shared<const localization::DistanceField>(std::move(*field_or));

  // Ground-truth distance of the real drive to the vehicle roads (how "on road" it is).
  std::vector<double> gt_dist;
  for (const localization::Pose2d& p : drive->truth_map) gt_dist.push_back(field->BilinearM({p.x_m, p.y_m}));
  std::vector<double> off_dist;
  for (const localization::Pose2d& p : offroad.truth_map) off_dist.push_back(field->BilinearM({p.x_m, p.y_m}));

  OsmRunOptions ro;
  ro.update_stride = o.update_stride;
  if (o.road_coeff >= 0.0) ro.filter.sensor.road_coeff = o.road_coeff;
  if (o.nonroad_coeff >= 0.0) ro.filter.sensor.nonroad_coeff = o.nonroad_coeff;
  if (o.max_cells >= 0) ro.filter.sensor.max_cells = static_cast<size_t>(o.max_cells);
  if (o.global_radius_m > 0.0) ro.filter.global_radius_m = o.global_radius_m;
  ro.global_offset_m = o.global_offset_m;
  if (o.global_particles > 0) ro.filter.global_particles = static_cast<size_t>(o.global_particles);
  if (o.shrink >= 0) ro.filter.shrink_when_converged = o.shrink != 0;
  if (o.temper > 0.0) ro.filter.unconverged_likelihood_scale = o.temper;
  if (o.kld >= 0) ro.filter.adaptive.kld_sampling = o.kld != 0;
  if (o.init_road_distance_m >= 0.0) ro.filter.adaptive.init_max_road_distance_m = o.init_road_distance_m;
  if (o.cell_budget >= 0) ro.filter.adaptive.unconverged_cell_budget = static_cast<size_t>(o.cell_budget);
  if (o.road_aligned_fraction >= 0.0) ro.filter.adaptive.road_aligned_fraction = o.road_aligned_fraction;
  if (o.update_every > 0) ro.filter.adaptive.unconverged_update_every = static_cast<size_t>(o.update_every);
  ro.global_area = start_box;

  std::vector<Setting> settings;
  for (double e : o.error_rates) {
    settings.push_back({"err" + std::to_string(static_cast<int>(std::lround(e * 100))), e, false});
  }
  if (o.offroad) settings.push_back({"offroad", 0.0, true});
  std::vector<LocalizerMethod> methods;
  for (const std::string& m : o.methods) {
    StatusOr<LocalizerMethod> parsed = localization::ParseLocalizerMethod(m);
    if (!parsed.ok()) return Fail(parsed.status());
    methods.push_back(*parsed);
  }
  if (methods.empty() || o.error_rates.empty()) return Fail(InvalidArgumentError("--methods / --error-rates: empty"));
  std::vector<std::string> tasks;
  if (o.tracking) tasks.push_back("tracking");
  if (o.global) tasks.push_back("global");
  if (tasks.empty()) return Fail(InvalidArgumentError("--no-tracking with --no-global: nothing to run"));
  std::vector<Job> jobs;
  for (const std::string& task : tasks) {
    for (const Setting& s : settings) {
      for (LocalizerMethod m : methods) {
        // The baselines do not read the scans: one classification setting is enough for them.
        if (m != LocalizerMethod::kRoadClassification && !s.offroad && s.error_rate != o.error_rates.front()) continue;
        for (int r = 0; r < o.runs; ++r) jobs.push_back({task, s, m, r});
      }
    }
  }
  // Longest jobs first (ours, global) so that the threads finish together.
  std::stable_sort(jobs.begin(), jobs.end(), [](const Job& a, const Job& b) {
    auto cost = [](const Job& j) {
      return (j.task == "global" ? 10 : 1) * (j.method == LocalizerMethod::kRoadClassification ? 10 : 1);
    };
    return cost(a) > cost(b);
  });
  std::vector<OsmRunResult> results(jobs.size());
  std::atomic<size_t> next{0};
  std::mutex err_mu;
  Status first_error;
  auto worker = [&]() {
    for (size_t i = next++; i < jobs.size(); i = next++) {
      const Job& j = jobs[i];
      OsmRunSpec spec;
      spec.method = j.method;
      spec.mode = j.task == "global" ? InitMode::kGlobal : InitMode::kTracking;
      spec.error_rate = j.setting.error_rate;
      spec.seed = static_cast<uint64_t>(j.run + 1);
      StatusOr<OsmRunResult> r = RunOsmLocalization(j.setting.offroad ? offroad : *drive, field, spec, ro);
      if (!r.ok()) {
        std::lock_guard<std::mutex> lock(err_mu);
        if (first_error.ok()) first_error = r.status();
        continue;
      }
      results[i] = std::move(*r);
    }
  };
  std::vector<std::thread> pool;
  for (int t = 0; t < std::max(1, o.threads); ++t) pool.emplace_back(worker);
  for (std::thread& t : pool) t.join();
  if (!first_error.ok()) return Fail(first_error);

  // Aggregate per task / setting / method.
  std::map<std::string, std::vector<const OsmRunResult*>> groups;
  for (size_t i = 0; i < jobs.size(); ++i) {
    groups[jobs[i].task + "/" + jobs[i].setting.name + "/" + std::string(LocalizerMethodName(jobs[i].method))]
        .push_back(&results[i]);
  }
  json res = json::object();
  std::map<std::string, ErrorCurve> curves;
  for (const auto& [key, runs] : groups) {
    std::vector<double> pooled, run_means, converge, first_below, final_err, phase_s, phase_particles;
    double compute = 0.0, drive_s = 0.0, phase_compute = 0.0, phase_drive = 0.0;
    size_t max_particles = 0;
    size_t updates = 0, converged = 0;
    const size_t frames = runs.front()->error_m.size();
    ErrorCurve curve;
    curve.mean_m.assign(frames, 0.0);
    for (const OsmRunResult* r : runs) {
      pooled.insert(pooled.end(), r->error_m.begin(), r->error_m.end());
      run_means.push_back(Mean(r->error_m));
      final_err.push_back(r->error_m.back());
      compute += r->compute_s;
      drive_s += r->drive_s;
      updates += r->updates;
      if (r->converge_s >= 0.0) {
        ++converged;
        converge.push_back(r->converge_s);
      }
      if (r->first_below_s >= 0.0) first_below.push_back(r->first_below_s);
      phase_s.push_back(r->global_phase_s);
      phase_particles.push_back(r->mean_particles_global_phase);
      phase_compute += r->global_phase_compute_s;
      phase_drive += r->global_phase_s;
      max_particles = std::max(max_particles, r->max_particles);
      for (size_t k = 0; k < frames; ++k) curve.mean_m[k] += r->error_m[k] / static_cast<double>(runs.size());
    }
    const size_t a = key.find('/'), b = key.rfind('/');
    const std::string task = key.substr(0, a), setting = key.substr(a + 1, b - a - 1), method = key.substr(b + 1);
    json g = {{"runs", runs.size()},
              {"mean_error_m", Mean(pooled)},
              {"median_error_m", Quantile(pooled, 0.5)},
              {"p95_error_m", Quantile(pooled, 0.95)},
              {"per_run_mean_error_m", run_means},
              {"final_error_m", final_err},
              {"converged_runs", converged},
              {"time_to_converge_s", converge.empty() ? json(nullptr) : json(Mean(converge))},
              {"time_to_converge_median_s", converge.empty() ? json(nullptr) : json(Quantile(converge, 0.5))},
              {"first_below_5m_s", first_below.empty() ? json(nullptr) : json(Mean(first_below))},
              {"cpu_s", compute},
              {"realtime_factor", compute > 0.0 ? drive_s / compute : 0.0},
              {"ms_per_update", updates > 0 ? 1000.0 * compute / static_cast<double>(updates) : 0.0},
              {"final_particles", runs.front()->final_particles},
              {"max_particles", max_particles},
              {"global_phase",
               {{"what", "from the start until the filter's particles first agree (spread < converged_std_m)"},
                {"duration_s_per_run", phase_s},
                {"mean_particles_per_run", phase_particles},
                {"cpu_s", phase_compute},
                {"realtime_factor", phase_compute > 0.0 ? phase_drive / phase_compute : 0.0}}}};
    res[task][setting][method] = g;
    const OsmEvalDrive& d = setting == "offroad" ? offroad : *drive;
    curve.t_s = d.t_s;
    curve.name = method == "ours" ? "ours (" + setting + ")" : method;
    curves[key] = std::move(curve);
  }

  // Plots: methods per setting (Fig. 3.5 / 3.8), ours over error rates (Fig. 3.6).
  json pngs = json::array();
  std::error_code ec;
  std::filesystem::create_directories(o.png_dir, ec);
  for (const std::string& task : tasks) {
    for (const Setting& s : settings) {
      if (s.error_rate != o.error_rates.front() && !s.offroad) continue;
      std::vector<ErrorCurve> cs;
      for (const char* m : {"ours", "dist2street", "chamfer"}) {
        const auto it = curves.find(task + "/" + s.name + "/" + m);
        if (it != curves.end()) cs.push_back(it->second);
      }
      const std::string path = o.png_dir + "/osm_" + task + "_" + s.name + ".png";
      const std::string title = task + ", " + (s.offroad ? "SYNTHETIC off-road drive" : "real drive") +
                                ", SYNTHETIC scans " + s.name + ": mean error of " + std::to_string(o.runs) + " runs";
      Status w = WriteErrorPlotPng(path, title, cs);
      if (!w.ok()) return Fail(w);
      pngs.push_back(path);
    }
    std::vector<ErrorCurve> cs;
    for (const Setting& s : settings) {
      if (s.offroad) continue;
      cs.push_back(curves[task + "/" + s.name + "/ours"]);
    }
    const std::string path = o.png_dir + "/osm_" + task + "_error_rates.png";
    Status w = WriteErrorPlotPng(path, task + ": ours at classification error rates (SYNTHETIC scans, Fig. 3.6)", cs);
    if (!w.ok()) return Fail(w);
    pngs.push_back(path);
  }

  // Dead reckoning from the true start with the same odometry (seed 1): what the filter corrects.
  std::vector<double> dr_err;
  {
    const std::vector<localization::OdometryDelta> odo = SimulateOdometry(*drive, ro.odometry, 1);
    localization::Pose2d p = drive->truth_map[0];
    dr_err.push_back(0.0);
    for (size_t k = 0; k < odo.size(); ++k) {
      const double c = std::cos(p.yaw_rad), s = std::sin(p.yaw_rad);
      p = {p.x_m + c * odo[k].dx_m - s * odo[k].dy_m, p.y_m + s * odo[k].dx_m + c * odo[k].dy_m, p.yaw_rad + odo[k].dyaw_rad};
      dr_err.push_back(std::hypot(p.x_m - drive->truth_map[k + 1].x_m, p.y_m - drive->truth_map[k + 1].y_m));
    }
  }

  // Targets of the issue, measured.
  const std::string e0 = settings.front().name;
  auto get = [&](const std::string& task, const std::string& setting, const std::string& m, const char* f) {
    const json::json_pointer ptr("/" + task + "/" + setting + "/" + m + "/" + f);
    return res.contains(ptr) && res.at(ptr).is_number() ? res.at(ptr).get<double>() : std::nan("");
  };
  json targets = json::object();
  if (o.tracking) {
    targets["tracking_mean_error_m"] = {{"value", get("tracking", e0, "ours", "mean_error_m")}, {"target", "<= 3"}};
    targets["tracking_mean_error_m"]["met"] = targets["tracking_mean_error_m"]["value"].get<double>() <= 3.0;
    const double rt = get("tracking", e0, "ours", "realtime_factor");
    targets["realtime_factor_2000_particles"] = {{"value", rt}, {"target", ">= 50"}, {"met", rt >= 50.0},
                                                 {"ms_per_update", get("tracking", e0, "ours", "ms_per_update")}};
  }
  if (o.global) {
    const double conv_d = get("global", e0, "ours", "converged_runs");
    const size_t conv = std::isnan(conv_d) ? 0 : static_cast<size_t>(conv_d);
    targets["global_converged_runs"] = {{"value", conv}, {"of", o.runs}, {"target", ">= 90 % of the runs"},
                                        {"met", static_cast<double>(conv) >= 0.9 * o.runs}};
    const json::json_pointer phase("/global/" + e0 + "/ours/global_phase/realtime_factor");
    const double phase_rt = res.contains(phase) ? res.at(phase).get<double>() : 0.0;
    targets["global_phase_realtime_factor"] = {{"value", phase_rt}, {"target", ">= 20"}, {"met", phase_rt >= 20.0}};
  }
  bool beats = true;
  for (const std::string& task : tasks) {
    for (const std::string& s : {e0, std::string(o.offroad ? "offroad" : "")}) {
      if (s.empty()) continue;
      const double ours = get(task, s, "ours", "mean_error_m");
      beats = beats && ours < get(task, s, "dist2street", "mean_error_m") && ours < get(task, s, "chamfer", "mean_error_m");
    }
  }
  targets["ours_beats_both_baselines"] = {{"met", beats},
                                          {"compared", "mean error, every task, settings " + e0 + " and offroad"}};

  const localization::ParticleFilterOptions& f = ro.filter;
  json out = {
      {"command", "osm"},
      {"thesis", "ch. 3.5.3-3.5.5 (Fig. 3.5, 3.6, 3.8)"},
      {"quick", o.quick},
      {"data",
       {{"map", o.osm_file + " (real OSM, (c) OpenStreetMap contributors, ODbL)"},
        {"trajectory", synthetic_route ? drive->name + " on " + o.osm_file + " (SYNTHETIC ground truth)"
                       : o.oxts_dir + (csv ? " (CSV of ENU poses, ground truth)" : " (real KITTI OXTS GPS/INS, ground truth)")},
        {"drive", drive->name},
        {"frames", drive->truth_map.size()},
        {"duration_s", drive->duration_s()},
        {"origin", {{"lat_deg", origin.lat_deg}, {"lon_deg", origin.lon_deg}, {"alt_m", origin.alt_m}}},
        {"network", {{"vehicle_ways", net->stats.vehicle_ways}, {"foot_ways", net->stats.foot_ways},
                     {"nodes", net->graph.nodes_map.size()}, {"edges", net->graph.edges.size()}}},
        {"import_s", import_s},
        {"distance_field", {{"layers", o.layer}, {"resolution_m", field->resolution_m()},
                            {"cells", {field->width(), field->height()}}, {"build_s", field_s}}},
        {"truth_distance_to_road_m", {{"median", Quantile(gt_dist, 0.5)}, {"p95", Quantile(gt_dist, 0.95)}}},
        {"offroad_distance_to_road_m", {{"median", Quantile(off_dist, 0.5)}, {"p95", Quantile(off_dist, 0.95)}}}}},
      {"synthetic",
       {{"scans", "SYNTHETIC classified scans: cells of 1 m within 15 m of the true pose, road when the cell centre "
                  "is within 3 m of an OSM road of the field's layers (copied from the map, ch. 3.5.4); labels flipped at the error "
                  "rate"},
        {"odometry", "from the real OXTS vf and wz, with SYNTHETIC noise: forward " +
                         std::to_string(ro.odometry.forward_fraction) + " (fraction), yaw rate sigma " +
                         std::to_string(ro.odometry.yaw_rate_sigma_radps) + " rad/s, constant yaw bias " +
                         std::to_string(ro.odometry.yaw_bias_radps) + " rad/s"},
        {"offroad", "SYNTHETIC: the real drive shifted " + std::to_string(o.offroad_offset_m) +
                        " m to the left of its heading (ch. 3.5.5)"}}},
      {"config",
       {{"runs", o.runs},
        {"tracking", {{"particles", f.tracking_particles}, {"sigma_xy_m", f.tracking_sigma_xy_m},
                      {"sigma_yaw_rad", f.tracking_sigma_yaw_rad}}},
        {"global", {{"start", o.start == "bbox" ? "anywhere in the road network's bounding box" : "disc"},
                    {"particles", f.global_particles},
                    {"start_particles", localization::GlobalStartParticles(
                                            o.start == "bbox" ? start_box.area_m2()
                                                              : std::numbers::pi * f.global_radius_m * f.global_radius_m,
                                            f)},
                    {"radius_m", f.global_radius_m},
                    {"centre_offset_from_truth_m", ro.global_offset_m},
                    {"bbox_m", o.start == "bbox" ? json::array({start_box.max_x_m - start_box.min_x_m,
                                                                start_box.max_y_m - start_box.min_y_m})
                                                 : json(nullptr)},
                    {"adaptive", {{"init_max_road_distance_m", f.adaptive.init_max_road_distance_m},
                                  {"road_aligned_fraction", f.adaptive.road_aligned_fraction},
                                  {"road_yaw_sigma_rad", f.adaptive.road_yaw_sigma_rad},
                                  {"kld_sampling", f.adaptive.kld_sampling},
                                  {"kld_epsilon", f.adaptive.kld_epsilon}, {"kld_z", f.adaptive.kld_z},
                                  {"kld_bins", {f.adaptive.kld_bin_xy_m, f.adaptive.kld_bin_yaw_rad}},
                                  {"unconverged_cell_budget", f.adaptive.unconverged_cell_budget},
                                  {"min_cells", f.adaptive.min_cells},
                                  {"unconverged_update_every", f.adaptive.unconverged_update_every}}},
                    {"shrinks_to", f.shrink_when_converged ? f.tracking_particles : f.global_particles}}},
        {"sensor", {{"d_m", f.sensor.max_dist_m}, {"road_coeff", f.sensor.road_coeff},
                    {"nonroad_coeff", f.sensor.nonroad_coeff}, {"max_cells_per_update", f.sensor.max_cells}}},
        {"unconverged_likelihood_scale", f.unconverged_likelihood_scale},
        {"dist2street_sigma_m", f.dist2street_sigma_m},
        {"chamfer", {{"sigma_m", f.chamfer_sigma_m}, {"window_m", f.chamfer_window_m}, {"spacing_m", f.chamfer_spacing_m}}},
        {"update_rate_hz", 10.0 / std::max(1, o.update_stride)},
        {"converge_bound_m", ro.converge_m},
        {"threads", o.threads},
        {"timing", "CPU time of the filter calls per run thread (one core), scan simulation excluded"}}},
      {"dead_reckoning_error_m", {{"mean", Mean(dr_err)}, {"final", dr_err.back()}}},
      {"results", res},
      {"targets", targets},
      {"pngs", pngs},
      {"wall_s", std::chrono::duration<double>(std::chrono::steady_clock::now() - wall0).count()}};
  if (as_json) {
    std::cout << out.dump(2) << "\n";
    return 0;
  }
  std::printf("mapeval osm: %zu frames (%.0f s) of %s on %s\n", drive->truth_map.size(), drive->duration_s(),
              drive->name.c_str(), o.osm_file.c_str());
  for (auto& [task, ts] : res.items()) {
    for (auto& [setting, ss] : ts.items()) {
      for (auto& [method, g] : ss.items()) {
        std::printf("  %-8s %-8s %-12s mean %7.2f  median %7.2f  p95 %7.2f m  converged %zu/%zu  %.0fx real time"
                    " (global phase %.0fx)\n",
                    task.c_str(), setting.c_str(), method.c_str(), g["mean_error_m"].get<double>(),
                    g["median_error_m"].get<double>(), g["p95_error_m"].get<double>(),
                    g["converged_runs"].get<size_t>(), g["runs"].get<size_t>(), g["realtime_factor"].get<double>(),
                    g["global_phase"]["realtime_factor"].get<double>());
      }
    }
  }
  std::printf("  targets: %s\n", targets.dump().c_str());
  return 0;
}

}  // namespace mapserver::eval
