#include "server/core/registration/lidar_odometry.h"

#include "server/core/registration/deskew.h"
#include "server/core/registration/scan_points.h"

#include <algorithm>
#include <cmath>
#include <utility>

namespace mapserver::registration {

LidarOdometry::LidarOdometry(LidarOdometryOptions options)
    : options_(std::move(options)), map_(options_.map_voxel_m, options_.max_points_per_voxel) {}

StatusOr<LidarOdometryStep> LidarOdometry::Add(const std::vector<PointXYZI>& raw_points_sensor) {
  std::vector<PointXYZI> compensated;
  if (options_.deskew && scans_ >= 2) compensated = Deskew(raw_points_sensor, last_motion_);
  const std::vector<PointXYZI>& points_sensor = compensated.empty() ? raw_points_sensor : compensated;
  const std::vector<Eigen::Vector3d> in_range =
      RegistrationPoints(points_sensor, options_.min_range_m, options_.max_range_m);
  if (in_range.empty()) return InvalidArgumentError("lidar odometry: no point within the range limits");
  const std::vector<Eigen::Vector3d> for_map = VoxelDownsample(
      in_range, options_.insert_voxel_m > 0.0 ? options_.insert_voxel_m : 0.5 * options_.map_voxel_m);
  const std::vector<Eigen::Vector3d> for_registration = VoxelDownsample(for_map, options_.registration_voxel_m);

  LidarOdometryStep step;
  step.registration_points = for_registration.size();
  if (scans_ > 0) {
    const Transform3d prediction = T_odom_sensor_ * last_motion_;
    std::vector<double> stages = options_.stages_m;
    if (stages.empty()) {
      double first = options_.max_correspondence_m;
      if (prediction_errors_ >= 2) {
        const double sigma = std::sqrt(prediction_error_sq_sum_ / static_cast<double>(prediction_errors_));
        first = std::clamp(3.0 * sigma, options_.min_correspondence_m, options_.max_correspondence_m);
      }
      stages = {first, first / 2.0};
    }
    StatusOr<IcpResult> icp = RegisterCoarseToFine(for_registration, map_, prediction, stages, options_.icp);
    if (!icp.ok()) return icp.status();
    const Transform3d deviation = prediction.inverse() * icp->T_target_source;
    const double angle = Eigen::AngleAxisd(deviation.linear()).angle();
    const double error_m = deviation.translation().norm() + 2.0 * (options_.max_range_m / 2.0) * std::sin(angle / 2.0);
    if (scans_ >= 2) {  // the first registration had no motion to predict with
      prediction_error_sq_sum_ += error_m * error_m;
      ++prediction_errors_;
    }
    step.icp = *icp;
    step.registered = true;
    last_motion_ = Orthonormalized(T_odom_sensor_.inverse() * icp->T_target_source);
    T_odom_sensor_ = icp->T_target_source;
  }
  std::vector<Eigen::Vector3d> in_odom;
  in_odom.reserve(for_map.size());
  for (const Eigen::Vector3d& p : for_map) in_odom.push_back(T_odom_sensor_ * p);
  if (options_.map_scans > 0) {
    recent_.push_back(std::move(in_odom));
    while (recent_.size() > static_cast<size_t>(options_.map_scans)) recent_.pop_front();
    map_.Clear();
    for (auto it = recent_.rbegin(); it != recent_.rend(); ++it) map_.Add(*it);  // the newest first
  } else {
    map_.Add(in_odom);
    map_.RemoveFartherThan(T_odom_sensor_.translation(), options_.max_range_m);
  }
  ++scans_;
  step.T_odom_sensor = T_odom_sensor_;
  return step;
}

}  // namespace mapserver::registration
