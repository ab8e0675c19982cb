#include "tests/eval/lidar_odometry_command.h"

#include <nlohmann/json.hpp>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <functional>

#include "common/status.h"
#include "readers/kitti_odometry.h"
#include "readers/kitti_tracking.h"
#include "readers/kitti_velodyne.h"
#include "server/core/registration/lidar_odometry.h"
#include "tests/eval/odometry_eval.h"

namespace mapserver::eval {
namespace {

namespace fs = std::filesystem;
using nlohmann::json;

// The frames of one set: a scan reader and the true sensor poses in the first scan's frame.
struct OdometrySet {
  std::string name, dir, format, truth;
  std::vector<Transform3d> T_first_sensor;
  std::function<StatusOr<Scan>(size_t)> read;
};

StatusOr<OdometrySet> LoadSet(const std::string& name, const std::string& dir, const std::string& format) {
  std::error_code ec;
  if (!fs::is_directory(dir, ec)) return NotFoundError("--set " + name + ": " + dir + " is not a folder");
  OdometrySet set{name, dir, format, "", {}, {}};
  if (format == "kitti-tracking") {
    StatusOr<readers::KittiTrackingSequence> seq = readers::OpenKittiDrive(dir);
    if (!seq.ok()) return seq.status();
    auto shared = std::make_shared<readers::KittiTrackingSequence>(std::move(*seq));
    for (const int f : shared->scan_frames) set.T_first_sensor.push_back(shared->T_velo_a_velo_b(shared->scan_frames[0], f));
    set.read = [shared](size_t i) { return shared->ReadScan(shared->scan_frames[i]); };
    set.truth = "OXTS poses (GPS/INS) through the IMU-to-Velodyne calibration";
    return set;
  }
  if (format == "kitti-odometry") {
    std::vector<std::string> files;
    for (fs::directory_iterator it(dir + "/velodyne", ec), end; !ec && it != end; it.increment(ec)) {
      if (it->path().extension() == ".bin") files.push_back(it->path().string());
    }
    std::sort(files.begin(), files.end());
    if (files.empty()) return NotFoundError("--set " + name + ": " + dir + "/velodyne has no .bin scans");
    StatusOr<std::vector<Transform3d>> camera = readers::ReadKittiOdometryPoses(dir + "/poses.txt");
    if (!camera.ok()) return camera.status();
    StatusOr<readers::KittiOdometryCalib> calib = readers::ReadKittiOdometryCalib(dir + "/calib.txt");
    if (!calib.ok()) return calib.status();
    const std::vector<Transform3d> T_velo0_velo = readers::LidarPosesFromCameraPoses(*camera, calib->T_cam0_velo);
    if (T_velo0_velo.size() < files.size()) {
      return InvalidArgumentError(dir + "/poses.txt: " + std::to_string(T_velo0_velo.size()) + " poses for " +
                                  std::to_string(files.size()) + " scans");
    }
    set.T_first_sensor.assign(T_velo0_velo.begin(), T_velo0_velo.begin() + static_cast<long>(files.size()));
    set.read = [files](size_t i) { return readers::ReadKittiVelodyneBin(files[i]); };
    set.truth = "poses.txt (camera 0) through calib.txt's Tr";
    return set;
  }
  return InvalidArgumentError("--set " + name + ": unknown format \"" + format + "\" (kitti-tracking, kitti-odometry)");
}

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

StatusOr<json> EvaluateSet(const OdometrySet& set, const LidarOdometryCommandOptions& o) {
  registration::LidarOdometryOptions lo;
  lo.map_voxel_m = o.voxel_m;
  lo.registration_voxel_m = 1.5 * o.voxel_m;
  lo.max_range_m = o.max_range_m;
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
              {"frames", set.T_first_sensor.size()}, {"length_m", lidar.length_m}};
  out["lidar_odometry"] = lidar_json;
  out["chained_with_synthetic_drift"] = ErrorsJson(drifted);
  return out;
}

}  // namespace

int RunLidarOdometryCommand(const LidarOdometryCommandOptions& o, bool as_json) {
  std::vector<std::string> specs = o.sets;
  if (specs.empty()) {
    specs = {"kitti-tracking-0000=" + o.data_dir + "/kitti-tracking-0000:kitti-tracking",
             "kitti00-semantic-mini=" + o.data_dir + "/kitti00-semantic-mini:kitti-odometry"};
  }
  json report = {{"options",
                  {{"voxel_m", o.voxel_m},
                   {"max_range_m", o.max_range_m},
                   {"synthetic_drift", {{"scale_error", o.drift_scale_error}, {"yaw_deg_per_100m", o.drift_yaw_deg_per_100m}}}}},
                 {"sets", json::array()}};
  for (const std::string& spec : specs) {
    const size_t eq = spec.find('='), colon = spec.rfind(':');
    if (eq == std::string::npos || eq == 0 || colon == std::string::npos || colon < eq + 2) {
      std::fprintf(stderr, "mapeval lidar-odometry: --set: expected NAME=DIR:FORMAT, got \"%s\"\n", spec.c_str());
      return 2;
    }
    StatusOr<OdometrySet> set = LoadSet(spec.substr(0, eq), spec.substr(eq + 1, colon - eq - 1), spec.substr(colon + 1));
    if (!set.ok()) {
      std::fprintf(stderr, "mapeval lidar-odometry: %s\n", set.status().ToString().c_str());
      return 1;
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
    std::printf("  lidar odometry: %.1f ms per scan (p95 %.1f), %zu registration failures\n",
                s["lidar_odometry"]["ms_per_scan_mean"].get<double>(), s["lidar_odometry"]["ms_per_scan_p95"].get<double>(),
                s["lidar_odometry"]["registration_failures"].get<size_t>());
  }
  return 0;
}

}  // namespace mapserver::eval
