// The localizer interface of the OSM localization (thesis ch. 3.3, 3.5.1–3.5.2): a filter over the
// robot pose (x, y, yaw) in the map frame, fed with odometry and classified scans. Implemented by
// the particle filter with the road sensor model (eq. 3.3–3.7) and the baselines Dist2Street and
// the odometry-path chamfer match (OpenSlamLike); see particle_filter.h for MakeLocalizer.
// Thread-safety: a Localizer is not thread-safe; use one per robot stream.
#pragma once

#include <Eigen/Core>
#include <cstddef>
#include <cstdint>
#include <string_view>

#include "server/core/localization/classified_grid.h"
#include "common/status.h"

namespace mapserver::localization {

// A planar pose T_map_base: position of the base in the map frame [m] and its yaw (0 = east,
// counter-clockwise positive) [rad].
struct Pose2d {
  double x_m = 0.0;
  double y_m = 0.0;
  double yaw_rad = 0.0;
};

// Odometry between two updates: the motion of the base expressed in the base frame at the start
// of the motion (T_base0_base1): x forward, y left [m], yaw [rad].
struct OdometryDelta {
  double dx_m = 0.0;
  double dy_m = 0.0;
  double dyaw_rad = 0.0;
};

struct PoseEstimate {
  // Weighted mean of the particles; the yaw is the weighted circular mean.
  Pose2d T_map_base;
  // Weighted covariance of (x [m], y [m], yaw [rad]); yaw deviations wrapped around the mean.
  Eigen::Matrix3d covariance = Eigen::Matrix3d::Zero();
  // The particles agree: the largest position standard deviation is below the configured bound.
  bool converged = false;
  size_t num_particles = 0;
  double n_eff = 0.0;  // eq. 3.1 on the current weights
};

enum class InitMode {
  kTracking,  // Gaussian around a rough pose (default σ 20 m, 0.15 rad; 2000 particles)
  kGlobal,    // uniform in a circle around a rough position, any yaw (default 250 m; 20000 particles)
};

// An axis-aligned box in the map frame [m]; empty by default.
struct AreaMap {
  double min_x_m = 0.0, min_y_m = 0.0, max_x_m = 0.0, max_y_m = 0.0;
  bool empty() const { return !(max_x_m > min_x_m && max_y_m > min_y_m); }
  double area_m2() const { return empty() ? 0.0 : (max_x_m - min_x_m) * (max_y_m - min_y_m); }
};

struct LocalizerInit {
  InitMode mode = InitMode::kTracking;
  Pose2d pose;             // the rough pose; its yaw is ignored by kGlobal
  double sigma_xy_m = -1;  // < 0: the localizer's default
  double sigma_yaw_rad = -1;
  double radius_m = -1;
  // kGlobal only: when not empty, the particles start anywhere in this box (e.g. the road
  // network's bounding box) instead of the circle around `pose`.
  AreaMap area_map;
  size_t num_particles = 0;  // 0: the localizer's default for the mode
  uint64_t seed = 1;
};

class Localizer {
 public:
  virtual ~Localizer() = default;

  // (Re)starts the filter. Errors: INVALID_ARGUMENT naming the field (non-finite pose, negative
  // spreads).
  virtual Status Init(const LocalizerInit& init) = 0;
  // Moves every hypothesis by the odometry (with the motion model's noise).
  // Errors: FAILED_PRECONDITION before Init; INVALID_ARGUMENT for non-finite values.
  virtual Status Predict(const OdometryDelta& odometry) = 0;
  // Weighs the hypotheses with a classified scan taken at the current pose, resampling when
  // N_eff < N/2. Errors: FAILED_PRECONDITION before Init; INVALID_ARGUMENT for a bad grid.
  virtual Status Update(const ClassifiedGrid& grid) = 0;
  // Errors: FAILED_PRECONDITION before Init.
  virtual StatusOr<PoseEstimate> Estimate() const = 0;
  // "ours", "dist2street" or "chamfer".
  virtual std::string_view Name() const = 0;
};

}  // namespace mapserver::localization
