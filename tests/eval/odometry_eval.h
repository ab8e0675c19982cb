// Odometry against ground truth, KITTI's way (issue 20): relative translation error in % of the
// distance and rotation error in deg/m over every segment of each length the trajectory allows
// (each frame a start; the segment ends at the first frame at least the length farther along the
// true path), plus the position error at each frame with the start frames aligned. And odometry
// chained from the true frame-to-frame motion with SYNTHETIC drift, the baseline a robot's
// wheel/INS odometry gives.
// Thread-safety: plain functions.
#pragma once

#include <vector>

#include "common/pose.h"

namespace mapserver::eval {

struct SegmentErrors {
  double length_m = 0.0;
  size_t segments = 0;
  double translation_pct = 0.0;     // mean over the segments
  double rotation_deg_per_m = 0.0;  // mean over the segments
};

struct TrajectoryErrors {
  double length_m = 0.0;  // of the true path
  std::vector<SegmentErrors> by_length;  // lengths with at least one segment
  double translation_pct = 0.0;     // mean over every segment of every length (KITTI's figure)
  double rotation_deg_per_m = 0.0;
  double mean_position_error_m = 0.0;
  double max_position_error_m = 0.0;
  double end_position_error_m = 0.0;
};

// `truth` and `estimate` are poses of the sensor in their own first frame's frame, one per
// frame. Lengths longer than the path are left out.
TrajectoryErrors CompareTrajectories(const std::vector<Transform3d>& truth, const std::vector<Transform3d>& estimate,
                                     const std::vector<double>& lengths_m);

// SYNTHETIC drift: each true frame-to-frame motion with its translation scaled by
// 1 + scale_error and a yaw of yaw_deg_per_100m per 100 m of it added.
struct SyntheticDrift {
  double scale_error = 0.02;
  double yaw_deg_per_100m = 1.0;
};
std::vector<Transform3d> ChainWithDrift(const std::vector<Transform3d>& truth, const SyntheticDrift& drift);

}  // namespace mapserver::eval
