#include "server/core/localization/road_features.h"

#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cmath>
#include <limits>
#include <string>

namespace mapserver::localization {

const std::array<const char*, kNumRoadFeatures> kRoadFeatureNames = {
    "mean_z", "std_z", "mean_intensity_sq", "std_intensity", "plane_rms_distance",
    "normal_x", "normal_y", "normal_z", "max_height_difference"};

Status RoadGridOptions::Validate() const {
  if (!(cell_size_m > 0.0 && cell_size_m <= 100.0)) return InvalidArgumentError("cell_size_m: must be in (0, 100]");
  if (!(min_range_m >= 0.0)) return InvalidArgumentError("min_range_m: must be >= 0");
  if (!(max_range_m > min_range_m) || !std::isfinite(max_range_m)) {
    return InvalidArgumentError("max_range_m: must be finite and > min_range_m");
  }
  if (max_range_m / cell_size_m > 500.0) {
    return InvalidArgumentError("max_range_m: at most 500 cells of cell_size_m from the robot");
  }
  if (min_points_per_cell < 3) return InvalidArgumentError("min_points_per_cell: must be >= 3 (a plane needs 3 points)");
  return Status::Ok();
}

namespace {

// Sums over a cell's points; x, y relative to the cell centre for numerical range.
struct Accumulator {
  int n = 0;
  Eigen::Vector3d s = Eigen::Vector3d::Zero();
  Eigen::Matrix3d ss = Eigen::Matrix3d::Zero();
  double si = 0.0;
  double sii = 0.0;
  double z_min = std::numeric_limits<double>::infinity();
  double z_max = -std::numeric_limits<double>::infinity();
};

}  // namespace

StatusOr<RoadFeatureGrid> ComputeRoadFeatures(std::span<const PointXYZI> points_sensor,
                                              const Transform3d& T_base_sensor, const RoadGridOptions& options) {
  MAPSERVER_RETURN_IF_ERROR(options.Validate());
  const double cell = options.cell_size_m;
  const int half = static_cast<int>(std::ceil(options.max_range_m / cell));  // cells per side of the origin
  const int side = 2 * half;
  std::vector<int32_t> dense(static_cast<size_t>(side) * static_cast<size_t>(side), -1);
  std::vector<Accumulator> acc;
  std::vector<int32_t> point_acc(points_sensor.size(), -1);
  const double max_r2 = options.max_range_m * options.max_range_m;
  const double min_r2 = options.min_range_m * options.min_range_m;

  for (size_t i = 0; i < points_sensor.size(); ++i) {
    const PointXYZI& q = points_sensor[i];
    if (!std::isfinite(q.x) || !std::isfinite(q.y) || !std::isfinite(q.z) || !std::isfinite(q.intensity)) continue;
    const Eigen::Vector3d p = T_base_sensor * Eigen::Vector3d(q.x, q.y, q.z);
    const double r2 = p.x() * p.x() + p.y() * p.y();
    if (r2 < min_r2) continue;
    const int ix = static_cast<int>(std::floor(p.x() / cell));
    const int iy = static_cast<int>(std::floor(p.y() / cell));
    if (ix < -half || ix >= half || iy < -half || iy >= half) continue;
    const Eigen::Vector2d center((ix + 0.5) * cell, (iy + 0.5) * cell);
    if (center.squaredNorm() > max_r2) continue;
    const size_t d = static_cast<size_t>(iy + half) * static_cast<size_t>(side) + static_cast<size_t>(ix + half);
    if (dense[d] < 0) {
      dense[d] = static_cast<int32_t>(acc.size());
      acc.emplace_back();
    }
    Accumulator& a = acc[static_cast<size_t>(dense[d])];
    const Eigen::Vector3d rel(p.x() - center.x(), p.y() - center.y(), p.z());
    ++a.n;
    a.s += rel;
    a.ss.noalias() += rel * rel.transpose();
    const double intensity = static_cast<double>(q.intensity);
    a.si += intensity;
    a.sii += intensity * intensity;
    a.z_min = std::min(a.z_min, p.z());
    a.z_max = std::max(a.z_max, p.z());
    point_acc[i] = dense[d];
  }

  RoadFeatureGrid grid;
  grid.cell_size_m = cell;
  std::vector<int32_t> acc_to_cell(acc.size(), -1);
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> solver;
  for (int iy = -half; iy < half; ++iy) {
    for (int ix = -half; ix < half; ++ix) {
      const int32_t k = dense[static_cast<size_t>(iy + half) * static_cast<size_t>(side) + static_cast<size_t>(ix + half)];
      if (k < 0) continue;
      const Accumulator& a = acc[static_cast<size_t>(k)];
      if (a.n < options.min_points_per_cell) {
        ++grid.skipped_cells;
        continue;
      }
      const double n = a.n;
      const Eigen::Vector3d mean = a.s / n;
      const Eigen::Matrix3d cov = a.ss / n - mean * mean.transpose();
      solver.compute(cov);
      // Eigenvalues ascending: the first eigenvector is the plane normal.
      Eigen::Vector3d normal = solver.eigenvectors().col(0);
      if (normal.z() < 0.0) normal = -normal;
      const double mean_i = a.si / n;
      RoadCellFeatures f;
      f.index = {ix, iy};
      f.center_base = {(ix + 0.5) * cell, (iy + 0.5) * cell};
      f.num_points = a.n;
      f.values[0] = static_cast<float>(mean.z());
      f.values[1] = static_cast<float>(std::sqrt(std::max(0.0, cov(2, 2))));
      f.values[2] = static_cast<float>(a.sii / n);
      f.values[3] = static_cast<float>(std::sqrt(std::max(0.0, a.sii / n - mean_i * mean_i)));
      f.values[4] = static_cast<float>(std::sqrt(std::max(0.0, solver.eigenvalues()(0))));
      f.values[5] = static_cast<float>(normal.x());
      f.values[6] = static_cast<float>(normal.y());
      f.values[7] = static_cast<float>(normal.z());
      f.values[8] = static_cast<float>(a.z_max - a.z_min);
      acc_to_cell[static_cast<size_t>(k)] = static_cast<int32_t>(grid.cells.size());
      grid.cells.push_back(f);
    }
  }
  grid.point_cell.resize(points_sensor.size(), -1);
  for (size_t i = 0; i < points_sensor.size(); ++i) {
    if (point_acc[i] >= 0) grid.point_cell[i] = acc_to_cell[static_cast<size_t>(point_acc[i])];
  }
  return grid;
}

}  // namespace mapserver::localization
