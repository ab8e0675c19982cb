// LiDAR odometry for robots without usable wheel odometry (issue 20): each scan is registered to
// a local map of the scans before it (scan-to-local-map, in the spirit of KISS-ICP; not copied).
//
// Per scan: points closer than min_range_m (the robot itself) or farther than max_range_m are
// dropped; the map takes the scan voxelised at map_voxel_m / 2, registration uses it voxelised
// at registration_voxel_m; the prediction is the last pose times the last motion (constant
// velocity); ICP (icp.h) against the local map, coarse to fine from a correspondence distance
// that adapts to how well the prediction has held: three times the root mean square of the past
// prediction errors (translation plus the rotation's arc at max_range_m / 2), within
// [min_correspondence_m, max_correspondence_m], then half of it (the fixed
// stages_m, when given, instead); the registered scan joins the map,
// and voxels farther than max_range_m from the sensor are dropped. The first scan is the origin
// (T_odom_sensor = identity): odom is the sensor's frame at the first scan.
// Thread-safety: one instance per robot, used from one thread.
#pragma once

#include <Eigen/Core>

#include <deque>
#include <vector>

#include "common/pose.h"
#include "common/scan.h"
#include "common/status.h"
#include "server/core/registration/icp.h"
#include "server/core/registration/voxel_point_map.h"

namespace mapserver::registration {

struct LidarOdometryOptions {
  double min_range_m = 3.0;
  double max_range_m = 100.0;
  double map_voxel_m = 1.0;
  double insert_voxel_m = 0.0;  // scans join the map voxelised at this (0: map_voxel_m / 2)
  int max_points_per_voxel = 20;
  double registration_voxel_m = 1.5;
  double min_correspondence_m = 0.5;
  double max_correspondence_m = 2.0;  // also the first scans', before any prediction error is known
  std::vector<double> stages_m;       // empty: adaptive
  // The local map holds the last this many scans (0: every scan within max_range_m). A short
  // memory keeps moving objects' trails out of it.
  int map_scans = 0;
  // Each scan compensated for the sweep's motion (deskew.h) with the last registered motion
  // (constant velocity; a scan a sweep period after the one before) before anything else.
  bool deskew = false;
  IcpOptions icp;
};

struct LidarOdometryStep {
  Transform3d T_odom_sensor = Transform3d::Identity();
  bool registered = false;  // false for the first scan
  IcpResult icp;
  size_t registration_points = 0;
};

class LidarOdometry {
 public:
  explicit LidarOdometry(LidarOdometryOptions options = {});

  // Registers the next scan. Errors: those of RegisterCoarseToFine (the pose then stays the
  // prediction and the scan does not join the map); INVALID_ARGUMENT for a scan with no point in
  // range.
  StatusOr<LidarOdometryStep> Add(const std::vector<PointXYZI>& points_sensor);

  const Transform3d& T_odom_sensor() const { return T_odom_sensor_; }
  const VoxelPointMap& local_map() const { return map_; }

 private:
  LidarOdometryOptions options_;
  VoxelPointMap map_;
  Transform3d T_odom_sensor_ = Transform3d::Identity();
  Transform3d last_motion_ = Transform3d::Identity();
  size_t scans_ = 0;
  std::deque<std::vector<Eigen::Vector3d>> recent_;  // map_scans > 0: the scans in the map (odom)
  double prediction_error_sq_sum_ = 0.0;
  size_t prediction_errors_ = 0;
};

}  // namespace mapserver::registration
