// Per-cell features for road / non-road classification of a LiDAR scan (thesis ch. 3.3.3): the
// scan is projected into a 2D grid (default 1 m cells) around the robot in its base frame, and
// every cell with enough points gets the features the thesis lists:
//   0 mean height          z_base [m]
//   1 height deviation     std of z_base [m]
//   2 mean squared intensity
//   3 intensity deviation  std of intensity
//   4 distance to the fitted plane: the RMS distance of the cell's points to their least-squares
//     plane (the thesis does not say which distance; this is the plane-fit residual) [m]
//   5,6,7 normal of that plane (x, y, z in the base frame, oriented so that z >= 0)
//   8 maximum height difference  max z_base - min z_base [m]
// Heights are in the base frame (z = 0 on the ground under the robot), so that models carry over
// between sensor mounts; T_base_sensor gives the mount.
// Cells with fewer than min_points_per_cell points are skipped (no features, not in the output).
// Thread-safety: free functions without shared state.
#pragma once

#include <Eigen/Core>
#include <array>
#include <cstdint>
#include <span>
#include <vector>

#include "common/pose.h"
#include "common/scan.h"
#include "common/status.h"

namespace mapserver::localization {

inline constexpr int kNumRoadFeatures = 9;
// Short names of the features, in order (for logs and model files).
extern const std::array<const char*, kNumRoadFeatures> kRoadFeatureNames;

struct RoadGridOptions {
  double cell_size_m = 1.0;
  // Cells whose centre is farther than this from the base origin (horizontally) are not built.
  double max_range_m = 40.0;
  // Points closer than this to the base origin (horizontally) are dropped: returns off the robot.
  double min_range_m = 2.0;
  // A plane needs 3 points; fewer than this and the cell is skipped (ch. 3.3.3 "too few points").
  int min_points_per_cell = 5;
  // INVALID_ARGUMENT naming the field: cell_size_m in (0, 100], max_range_m > min_range_m >= 0,
  // max_range_m / cell_size_m <= 2000, min_points_per_cell >= 3.
  Status Validate() const;
};

struct RoadCellFeatures {
  Eigen::Vector2i index = Eigen::Vector2i::Zero();  // floor(x_base / cell), floor(y_base / cell)
  Eigen::Vector2d center_base = Eigen::Vector2d::Zero();  // [m]
  int num_points = 0;
  std::array<float, kNumRoadFeatures> values{};
};

struct RoadFeatureGrid {
  double cell_size_m = 1.0;
  std::vector<RoadCellFeatures> cells;  // cells with >= min_points_per_cell points, row-major by index
  // Per input point: the index into `cells`, or -1 (out of range, non-finite, or a skipped cell).
  std::vector<int32_t> point_cell;
  size_t skipped_cells = 0;  // cells with 1 .. min_points_per_cell - 1 points
};

// Projects `points_sensor` through T_base_sensor into the grid and computes the features.
// Non-finite points are ignored. Errors: those of options.Validate().
StatusOr<RoadFeatureGrid> ComputeRoadFeatures(std::span<const PointXYZI> points_sensor,
                                              const Transform3d& T_base_sensor, const RoadGridOptions& options);

}  // namespace mapserver::localization
