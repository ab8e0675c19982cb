#include "tests/eval/lidar_odometry_command.h"

#include <nlohmann/json.hpp>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <functional>
#include <string>

#include "common/status.h"
#include "server/core/registration/lidar_odometry.h"
#include "tests/eval/odometry_eval.h"
#include "tests/eval/pose_sets.h"

namespace mapserver::eval {
namespace {

using nlohmann::json;

json ErrorsJson(const TrajectoryErrors& e) {
  json segments = json::array();
  for (const SegmentErrors& s : e.by_length) {
    segments.push_back({{"length_m", s.length_m},
                        {"segments", s.segments},
                        {"translation_pct", s.translation_pct},
                        {"rotation_deg_per_m", s.rotation_deg_per_m}});
  }
  return {{"translation_pct", e.translation_pct},
          {"rotation_deg_per_m", e.rotation_deg_per_m},
          {"by_length", segments},
          {"mean_position_error_m", e.mean_position_error_m},
          {"max_position_error_m", e.max_position_error_m},
          {"end_position_error_m", e.end_position_error_m}};
}

// How far the truth itself moves the sensor sideways: per scan pair with at least 0.1 m of
// forward motion, |lateral| / forward of the true translation in the sensor's frame [%]. A car's
// LiDAR moves almost only forward; a large share is an error of the truth (heading against
// course) that any odometry from the scans will be scored against.
json TruthLateralMotionJson(const std::vector<Transform3d>& T_first_sensor) {
  std::vector<double> pct;
  for (size_t i = 1; i < T_first_sensor.size(); ++i) {
    const Eigen::Vector3d d = (T_first_sensor[i - 1].inverse() * T_first_sensor[i]).translation();
    if (d.x() < 0.1) continue;
    pct.push_back(100.0 * std::abs(d.y()) / d.x());
  }
  if (pct.empty()) return {{"pairs", 0}};
  double sum = 0.0;
  size_t above_3 = 0;
  for (const double v : pct) {
    sum += v;
    above_3 += v > 3.0 ? 1 : 0;
  }
  return {{"pairs", pct.size()},
          {"mean_pct", sum / static_cast<double>(pct.size())},
          {"max_pct", *std::max_element(pct.begin(), pct.end())},
          {"pairs_above_3_pct", above_3}};
}

StatusOr<json> EvaluateSet(const PoseSet& full_set, const LidarOdometryCommandOptions& o) {
  PoseSet set = full_set;
  if (o.first_scan > 0 || o.num_scans > 0) {
    const size_t n = full_set.T_first_sensor.size();
    if (o.first_scan + 2 > n) {
      return InvalidArgumentError("--first-scan " + std::to_string(o.first_scan) + ": set " + full_set.name + " has " +
                                  std::to_string(n) + " scans");
    }
    const size_t end = o.num_scans > 0 ? std::min(n, o.first_scan + o.num_scans) : n;
    const Transform3d T_sub_first = full_set.T_first_sensor[o.first_scan].inverse();
    set.T_first_sensor.clear();
    set.timestamps_s.clear();
    for (size_t i = o.first_scan; i < end; ++i) {
      set.T_first_sensor.push_back(T_sub_first * full_set.T_first_sensor[i]);
      if (i < full_set.timestamps_s.size()) set.timestamps_s.push_back(full_set.timestamps_s[i]);
    }
    const size_t offset = o.first_scan;
    set.read = [read = full_set.read, offset](size_t i) { return read(i + offset); };
  }
  registration::LidarOdometryOptions lo;
  lo.map_voxel_m = o.voxel_m;
  lo.registration_voxel_m = 1.5 * o.voxel_m;
  lo.max_range_m = o.max_range_m;
  lo.deskew = o.deskew;
  registration::LidarOdometry odometry(lo);
  std::vector<Transform3d> estimate;
  std::vector<double> ms;
  size_t failures = 0;
  for (size_t i = 0; i < set.T_first_sensor.size(); ++i) {
    StatusOr<Scan> scan = set.read(i);
    if (!scan.ok()) return scan.status();
    const auto start = std::chrono::steady_clock::now();
    StatusOr<registration::LidarOdometryStep> step = odometry.Add(scan->points_sensor);
    ms.push_back(std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - start).count());
    if (!step.ok()) {
      ++failures;
      std::fprintf(stderr, "mapeval lidar-odometry: %s scan %zu: %s\n", set.name.c_str(), i, step.status().ToString().c_str());
    }
    estimate.push_back(odometry.T_odom_sensor());
  }
  const TrajectoryErrors lidar = CompareTrajectories(set.T_first_sensor, estimate, o.lengths_m);
  const std::vector<Transform3d> chained =
      ChainWithDrift(set.T_first_sensor, {o.drift_scale_error, o.drift_yaw_deg_per_100m});
  const TrajectoryErrors drifted = CompareTrajectories(set.T_first_sensor, chained, o.lengths_m);
  std::vector<double> sorted = ms;
  std::sort(sorted.begin(), sorted.end());
  double sum = 0.0;
  for (double v : ms) sum += v;
  json lidar_json = ErrorsJson(lidar);
  lidar_json["registration_failures"] = failures;
  lidar_json["ms_per_scan_mean"] = sum / static_cast<double>(ms.size());
  lidar_json["ms_per_scan_p95"] = sorted[static_cast<size_t>(0.95 * static_cast<double>(sorted.size() - 1))];
  json out = {{"name", set.name}, {"dir", set.dir}, {"format", set.format}, {"truth", set.truth},
              {"first_scan", o.first_scan}, {"frames", set.T_first_sensor.size()}, {"length_m", lidar.length_m},
              {"truth_lateral_motion", TruthLateralMotionJson(set.T_first_sensor)}};
  out["lidar_odometry"] = lidar_json;
  out["chained_with_synthetic_drift"] = ErrorsJson(drifted);
  return out;
}

}  // namespace

int RunLidarOdometryCommand(const LidarOdometryCommandOptions& o, bool as_json) {
  const std::vector<std::string> specs = o.sets.empty() ? DefaultPoseSetSpecs(o.data_dir) : o.sets;
  json report = {{"options",
                  {{"voxel_m", o.voxel_m},
                   {"max_range_m", o.max_range_m},
                   {"sweep_compensation", o.deskew},
                   {"synthetic_drift", {{"scale_error", o.drift_scale_error}, {"yaw_deg_per_100m", o.drift_yaw_deg_per_100m}}}}},
                 {"sets", json::array()}};
  for (const std::string& spec : specs) {
    StatusOr<PoseSet> set = LoadPoseSetSpec(spec);
    if (!set.ok()) {
      std::fprintf(stderr, "mapeval lidar-odometry: %s\n", set.status().ToString().c_str());
      return set.status().code() == StatusCode::kInvalidArgument ? 2 : 1;
    }
    StatusOr<json> result = EvaluateSet(*set, o);
    if (!result.ok()) {
      std::fprintf(stderr, "mapeval lidar-odometry: %s: %s\n", set->name.c_str(), result.status().ToString().c_str());
      return 1;
    }
    report["sets"].push_back(*result);
  }
  if (as_json) {
    std::printf("%s\n", report.dump(2).c_str());
    return 0;
  }
  for (const json& s : report["sets"]) {
    std::printf("%s (%s, %zu frames, %.1f m; truth: %s)\n", s["name"].get<std::string>().c_str(),
                s["dir"].get<std::string>().c_str(), s["frames"].get<size_t>(), s["length_m"].get<double>(),
                s["truth"].get<std::string>().c_str());
    for (const char* which : {"lidar_odometry", "chained_with_synthetic_drift"}) {
      const json& e = s[which];
      std::printf("  %-30s %.2f %% , %.4f deg/m, position error mean %.3f m, max %.3f m\n", which,
                  e["translation_pct"].get<double>(), e["rotation_deg_per_m"].get<double>(),
                  e["mean_position_error_m"].get<double>(), e["max_position_error_m"].get<double>());
    }
    const json& lateral = s["truth_lateral_motion"];
    if (lateral.contains("mean_pct")) {
      std::printf("  truth's own sideways motion: mean %.1f %%, max %.1f %% of forward, %zu of %zu pairs above 3 %%\n",
                  lateral["mean_pct"].get<double>(), lateral["max_pct"].get<double>(),
                  lateral["pairs_above_3_pct"].get<size_t>(), lateral["pairs"].get<size_t>());
    }
    std::printf("  lidar odometry: %.1f ms per scan (p95 %.1f), %zu registration failures\n",
                s["lidar_odometry"]["ms_per_scan_mean"].get<double>(), s["lidar_odometry"]["ms_per_scan_p95"].get<double>(),
                s["lidar_odometry"]["registration_failures"].get<size_t>());
  }
  return 0;
}

}  // namespace mapserver::eval
