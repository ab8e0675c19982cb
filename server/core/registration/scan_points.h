// The points of a scan that registration uses (issue 20): within [min_range_m, max_range_m] of
// the sensor and finite, and with `probabilities` (one per point, or empty) not more likely
// movable or moving than static. Frame: the sensor's.
// Thread-safety: pure function.
#pragma once

#include <Eigen/Core>

#include <vector>

#include "common/dynamic_probabilities.h"
#include "common/scan.h"

namespace mapserver::registration {

inline std::vector<Eigen::Vector3d> RegistrationPoints(const std::vector<PointXYZI>& points_sensor, double min_range_m,
                                                       double max_range_m,
                                                       const DynamicProbabilitiesPerPoint& probabilities = {}) {
  const bool labelled = probabilities.size() == points_sensor.size();
  const double min_sq = min_range_m * min_range_m;
  const double max_sq = max_range_m * max_range_m;
  std::vector<Eigen::Vector3d> kept;
  kept.reserve(points_sensor.size());
  for (size_t i = 0; i < points_sensor.size(); ++i) {
    if (labelled && probabilities[i].p_static < 0.5f) continue;
    const Eigen::Vector3d v(points_sensor[i].x, points_sensor[i].y, points_sensor[i].z);
    const double d_sq = v.squaredNorm();
    if (d_sq >= min_sq && d_sq <= max_sq && v.allFinite()) kept.push_back(v);
  }
  return kept;
}

}  // namespace mapserver::registration
