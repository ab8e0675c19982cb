// `mapeval lidar-odometry`: LiDAR odometry (server/core/registration/lidar_odometry.h) on real
// scans against their ground truth (KITTI's relative errors, odometry_eval.h), next to the true
// frame-to-frame motion chained with SYNTHETIC drift; ms per scan on one core.
#pragma once

#include <string>
#include <vector>

namespace mapserver::eval {

struct LidarOdometryCommandOptions {
  std::string data_dir;
  // "NAME=DIR:FORMAT", FORMAT kitti-tracking (also a raw drive; OXTS ground truth) or
  // kitti-odometry (velodyne/ + poses.txt + calib.txt); empty: the shared kitti-tracking-0000
  // and kitti00-semantic-mini.
  std::vector<std::string> sets;
  std::vector<double> lengths_m = {1, 2, 5, 10, 20, 40, 100, 200, 400, 800};
  double voxel_m = 1.0;
  double max_range_m = 100.0;
  bool deskew = false;  // registration::LidarOdometryOptions::deskew
  // Only scans [first_scan, first_scan + num_scans) of each set (num_scans 0: to the end); the
  // odometry starts at first_scan.
  size_t first_scan = 0;
  size_t num_scans = 0;
  double drift_scale_error = 0.02;
  double drift_yaw_deg_per_100m = 1.0;
};

// Prints the report (JSON with as_json); returns the process exit code.
int RunLidarOdometryCommand(const LidarOdometryCommandOptions& options, bool as_json);

}  // namespace mapserver::eval
