#include "server/core/registration/map_localizer.h"

#include "server/core/registration/scan_points.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <numbers>
#include <string>
#include <unordered_map>
#include <unordered_set>
#include <utility>

namespace mapserver::registration {
namespace {

struct ColumnIndex {
  int32_t x = 0, y = 0;
  bool operator==(const ColumnIndex&) const = default;
};
struct ColumnIndexHash {
  size_t operator()(const ColumnIndex& c) const {
    return static_cast<size_t>(static_cast<uint64_t>(static_cast<uint32_t>(c.x)) * 73856093u ^
                               static_cast<uint64_t>(static_cast<uint32_t>(c.y)) * 19349669u);
  }
};

double AngleDistance(double a, double b) {
  return std::abs(std::remainder(a - b, 2.0 * std::numbers::pi));
}

// The voxels of `voxel_m` that hold points, for scoring poses by the points falling into them.
class Occupancy {
 public:
  Occupancy(const std::vector<Eigen::Vector3d>& points, double voxel_m) : inv_(1.0 / voxel_m) {
    voxels_.reserve(points.size() / 4 + 16);
    for (const Eigen::Vector3d& p : points) voxels_.insert(Index(p));
  }
  bool Occupied(const Eigen::Vector3d& p) const { return voxels_.count(Index(p)) > 0; }

 private:
  VoxelIndex Index(const Eigen::Vector3d& p) const {
    return {static_cast<int32_t>(std::floor(p.x() * inv_)), static_cast<int32_t>(std::floor(p.y() * inv_)),
            static_cast<int32_t>(std::floor(p.z() * inv_))};
  }
  double inv_;
  std::unordered_set<VoxelIndex, VoxelIndexHash> voxels_;
};

// The lowest static point of each map column of `step_m` (the ground where the column has any).
class GroundColumns {
 public:
  GroundColumns(const std::vector<Eigen::Vector3d>& points, double step_m) : step_(step_m) {
    for (const Eigen::Vector3d& p : points) {
      const ColumnIndex c = Of(p.x(), p.y());
      auto [it, added] = ground_.try_emplace(c, p.z());
      if (!added) it->second = std::min(it->second, p.z());
    }
  }
  ColumnIndex Of(double x, double y) const {
    return {static_cast<int32_t>(std::floor(x / step_)), static_cast<int32_t>(std::floor(y / step_))};
  }
  std::optional<double> GroundZ(double x, double y) const {
    const auto it = ground_.find(Of(x, y));
    if (it == ground_.end()) return std::nullopt;
    return it->second;
  }
  const std::unordered_map<ColumnIndex, double, ColumnIndexHash>& columns() const { return ground_; }
  double CenterX(const ColumnIndex& c) const { return (c.x + 0.5) * step_; }
  double CenterY(const ColumnIndex& c) const { return (c.y + 0.5) * step_; }

 private:
  double step_;
  std::unordered_map<ColumnIndex, double, ColumnIndexHash> ground_;
};

struct GridPose {
  double x = 0.0, y = 0.0, yaw = 0.0, z = 0.0;
  int score = 0;
};

// How many of `levelled` (the scan rotated into a z-up frame, yaw 0) fall into occupied voxels
// with the sensor at (x, y, z) and `yaw`.
int Score(const std::vector<Eigen::Vector3d>& levelled, const Occupancy& occupancy, const GridPose& pose) {
  const double c = std::cos(pose.yaw), s = std::sin(pose.yaw);
  int hits = 0;
  for (const Eigen::Vector3d& p : levelled) {
    const Eigen::Vector3d q(pose.x + c * p.x() - s * p.y(), pose.y + s * p.x() + c * p.y(), pose.z + p.z());
    if (occupancy.Occupied(q)) ++hits;
  }
  return hits;
}

// Every `stride`-th point of `points`, up to `count`.
std::vector<Eigen::Vector3d> Subsample(const std::vector<Eigen::Vector3d>& points, int count) {
  if (count <= 0 || points.size() <= static_cast<size_t>(count)) return points;
  std::vector<Eigen::Vector3d> out;
  out.reserve(static_cast<size_t>(count));
  const double stride = static_cast<double>(points.size()) / count;
  for (int i = 0; i < count; ++i) out.push_back(points[static_cast<size_t>(i * stride)]);
  return out;
}

// The best poses of `poses` (by score) apart from each other by distinct_m or distinct_rad, at
// most `count`.
std::vector<GridPose> BestDistinct(std::vector<GridPose> poses, size_t count, double distinct_m, double distinct_rad) {
  std::sort(poses.begin(), poses.end(), [](const GridPose& a, const GridPose& b) { return a.score > b.score; });
  std::vector<GridPose> out;
  for (const GridPose& p : poses) {
    if (out.size() >= count) break;
    const bool near_one = std::any_of(out.begin(), out.end(), [&](const GridPose& q) {
      return std::hypot(p.x - q.x, p.y - q.y) < distinct_m && AngleDistance(p.yaw, q.yaw) < distinct_rad;
    });
    if (!near_one) out.push_back(p);
  }
  return out;
}

// The height of the scan's ground in a frame rotated by R from the sensor's (z up): the
// `percentile` of the heights of its points within 20 m; nullopt without any.
std::optional<double> GroundHeight(const std::vector<Eigen::Vector3d>& scan_sensor, const Eigen::Matrix3d& R,
                                   double percentile) {
  std::vector<double> heights;
  for (const Eigen::Vector3d& p : scan_sensor) {
    if (p.head<2>().norm() < 20.0) heights.push_back(R.row(2).dot(p));
  }
  if (heights.empty()) return std::nullopt;
  const size_t at = std::min(heights.size() - 1, static_cast<size_t>(percentile * static_cast<double>(heights.size())));
  std::nth_element(heights.begin(), heights.begin() + static_cast<long>(at), heights.end());
  return heights[at];
}

void SortByStructureFit(std::vector<MapRegistration>* registrations) {
  std::stable_sort(registrations->begin(), registrations->end(), [](const MapRegistration& a, const MapRegistration& b) {
    return a.structure_inlier_fraction > b.structure_inlier_fraction;
  });
}

}  // namespace

// Registrations onto about the same pose count once (the first, the better one, is kept).
std::vector<MapRegistration> MapLocalizer::Distinct(std::vector<MapRegistration> registrations) const {
  std::vector<MapRegistration> out;
  for (MapRegistration& r : registrations) {
    const bool near_one = std::any_of(out.begin(), out.end(), [&](const MapRegistration& q) {
      const double d = (r.T_map_sensor.translation() - q.T_map_sensor.translation()).head<2>().norm();
      return d < options_.distinct_m &&
             AngleDistance(YawRad(r.T_map_sensor), YawRad(q.T_map_sensor)) < options_.distinct_rad;
    });
    if (!near_one) out.push_back(std::move(r));
  }
  return out;
}

MapLocalizer::MapLocalizer(std::shared_ptr<const StaticMapView> map, MapLocalizerOptions options)
    : map_(std::move(map)),
      options_(std::move(options)),
      target_(options_.target_voxel_m, options_.target_points_per_voxel) {}

std::vector<Eigen::Vector3d> MapLocalizer::ScanPoints(const std::vector<PointXYZI>& points_sensor,
                                                      const DynamicProbabilitiesPerPoint& probabilities) const {
  const std::vector<Eigen::Vector3d> kept =
      RegistrationPoints(points_sensor, options_.min_range_m, options_.max_range_m, probabilities);
  return VoxelDownsample(kept, options_.registration_voxel_m);
}

std::vector<Eigen::Vector3d> MapLocalizer::ReadTarget(const Eigen::AlignedBox3d& box_map) {
  const uint64_t version = map_->version();  // before the read: a change during it reads again
  std::vector<Eigen::Vector3d> points = map_->StaticPoints(box_map);
  target_.Clear();
  target_.Add(points);
  target_box_ = box_map;
  target_points_ = points.size();
  target_version_ = version;
  tracked_since_read_ = 0;
  return points;
}

size_t MapLocalizer::EnsureTarget(const Eigen::Vector3d& center_map) {
  const double keep = std::max(0.0, options_.max_range_m + options_.target_margin_m - options_.refresh_distance_m);
  const Eigen::Vector3d keep_half(keep, keep, 0.0);
  const bool near = target_box_ && target_box_->contains(center_map - keep_half) &&
                    target_box_->contains(center_map + keep_half);
  const bool changed = map_->version() != target_version_;
  const bool stale = changed && (target_points_ < options_.min_target_points ||
                                 tracked_since_read_ >= options_.refresh_frames);
  if (near && !stale) {
    ++tracked_since_read_;
    return target_points_;
  }
  const double half = options_.max_range_m + options_.target_margin_m;
  // Vertically the sensor's range too: a map on a slope.
  const Eigen::Vector3d half_box(half, half, std::min(half, 40.0));
  ReadTarget(Eigen::AlignedBox3d(center_map - half_box, center_map + half_box));
  return target_points_;
}

StatusOr<MapRegistration> MapLocalizer::RegisterFrom(const std::vector<Eigen::Vector3d>& scan,
                                                     const Transform3d& initial, const std::vector<double>& stages_m,
                                                     const IcpOptions& icp_options) const {
  StatusOr<IcpResult> icp = RegisterCoarseToFine(scan, target_, initial, stages_m, icp_options);
  if (!icp.ok()) return icp.status();
  MapRegistration out;
  out.T_map_sensor = icp->T_target_source;
  out.icp = *icp;
  out.registration_points = scan.size();
  out.target_points = target_points_;
  // Structure: the points above the scan's ground (the map frame's z is up), where two places
  // differ; the ground fits anywhere on a road.
  const double ground_z = GroundHeight(scan, out.T_map_sensor.linear(), options_.ground_percentile)
                              .value_or(-std::numeric_limits<double>::infinity());
  std::vector<Eigen::Vector3d> nearest;
  size_t inliers = 0, structure = 0, structure_inliers = 0;
  for (const Eigen::Vector3d& p : scan) {
    const Eigen::Vector3d q = out.T_map_sensor * p;
    const bool inlier = target_.Nearest(q, options_.inlier_m, 1, &nearest) > 0;
    const bool above = (out.T_map_sensor.linear() * p).z() > ground_z + options_.structure_above_ground_m;
    inliers += inlier ? 1 : 0;
    structure += above ? 1 : 0;
    structure_inliers += inlier && above ? 1 : 0;
  }
  out.inlier_fraction = scan.empty() ? 0.0 : static_cast<double>(inliers) / static_cast<double>(scan.size());
  out.structure_points = structure;
  out.structure_inlier_fraction =
      structure == 0 ? 0.0 : static_cast<double>(structure_inliers) / static_cast<double>(structure);
  return out;
}

StatusOr<MapRegistration> MapLocalizer::Track(const std::vector<PointXYZI>& points_sensor,
                                              const DynamicProbabilitiesPerPoint& probabilities,
                                              const Transform3d& T_map_sensor_predicted) {
  const std::vector<Eigen::Vector3d> scan = ScanPoints(points_sensor, probabilities);
  if (scan.empty()) return InvalidArgumentError("map registration: no point of the scan within the range limits");
  const size_t target_points = EnsureTarget(T_map_sensor_predicted.translation());
  if (target_points < options_.min_target_points) {
    return NotFoundError("map registration: the map holds " + std::to_string(target_points) +
                         " static points around the robot (need " + std::to_string(options_.min_target_points) + ")");
  }
  StatusOr<MapRegistration> registered =
      RegisterFrom(scan, T_map_sensor_predicted, options_.tracking_stages_m, options_.icp);
  if (Holds(registered, T_map_sensor_predicted).ok()) return registered;
  registered = RegisterFrom(scan, T_map_sensor_predicted, options_.stages_m, options_.icp);
  MAPSERVER_RETURN_IF_ERROR(Holds(registered, T_map_sensor_predicted));
  return registered;
}

Status MapLocalizer::Holds(const StatusOr<MapRegistration>& registered, const Transform3d& predicted) const {
  if (!registered.ok()) return registered.status();
  if (!registered->icp.converged) return FailedPreconditionError("map registration: ICP did not converge");
  if (registered->structure_inlier_fraction < options_.min_inlier_fraction) {
    return FailedPreconditionError("map registration: " + std::to_string(registered->structure_inlier_fraction) +
                                   " of the scan's points above the ground fit the map (need " +
                                   std::to_string(options_.min_inlier_fraction) + ")");
  }
  const Transform3d correction = predicted.inverse() * registered->T_map_sensor;
  const double correction_rad = Eigen::AngleAxisd(correction.linear()).angle();
  if (correction.translation().norm() > options_.max_correction_m || correction_rad > options_.max_correction_rad) {
    return FailedPreconditionError("map registration: moved the prediction by " +
                                   std::to_string(correction.translation().norm()) + " m, " +
                                   std::to_string(correction_rad) + " rad (at most " +
                                   std::to_string(options_.max_correction_m) + " m, " +
                                   std::to_string(options_.max_correction_rad) + " rad)");
  }
  return Status::Ok();
}

StatusOr<GlobalSearch> MapLocalizer::Search(const std::vector<PointXYZI>& points_sensor,
                                            const DynamicProbabilitiesPerPoint& probabilities,
                                            const Eigen::Matrix3d& R_level_sensor,
                                            const std::optional<Eigen::AlignedBox2d>& area_xy) {
  const std::vector<Eigen::Vector3d> scan = ScanPoints(points_sensor, probabilities);
  if (scan.empty()) return InvalidArgumentError("map search: no point of the scan within the range limits");
  const std::optional<Eigen::AlignedBox3d> bounds = map_->Bounds();
  if (!bounds) return NotFoundError("map search: the map holds nothing");
  Eigen::AlignedBox2d area = area_xy.value_or(Eigen::AlignedBox2d(bounds->min().head<2>(), bounds->max().head<2>()));
  if (area.volume() > options_.max_search_area_m2) {
    return NotFoundError("map search: the area is " + std::to_string(static_cast<int64_t>(area.volume())) +
                         " m^2, more than " + std::to_string(static_cast<int64_t>(options_.max_search_area_m2)) +
                         " m^2 are not searched (a GNSS fix or a pose narrows it)");
  }
  const double reach = options_.max_range_m + options_.target_margin_m;
  Eigen::AlignedBox3d read = *bounds;
  read.min().head<2>() = area.min() - Eigen::Vector2d(reach, reach);
  read.max().head<2>() = area.max() + Eigen::Vector2d(reach, reach);
  read = read.intersection(*bounds);
  if (read.isEmpty()) return NotFoundError("map search: the area is outside the map");
  const std::vector<Eigen::Vector3d> points = ReadTarget(read);
  if (points.size() < options_.min_target_points) {
    return NotFoundError("map search: the map holds " + std::to_string(points.size()) +
                         " static points around the area (need " + std::to_string(options_.min_target_points) + ")");
  }

  // The scan levelled (z up, yaw 0 where the sensor's x points), and its height above its ground.
  const double yaw_sensor = std::atan2(R_level_sensor(1, 0), R_level_sensor(0, 0));
  const Eigen::Matrix3d R_level = Eigen::AngleAxisd(-yaw_sensor, Eigen::Vector3d::UnitZ()).toRotationMatrix() * R_level_sensor;
  std::vector<Eigen::Vector3d> levelled;
  levelled.reserve(scan.size());
  for (const Eigen::Vector3d& p : scan) levelled.push_back(R_level * p);
  const std::optional<double> scan_ground_z = GroundHeight(scan, R_level, options_.ground_percentile);
  if (!scan_ground_z) return InvalidArgumentError("map search: the scan has no point within 20 m");
  const double sensor_above_ground_m = -*scan_ground_z;

  GlobalSearch out;
  const auto grid_poses = [&](double step_m, double yaw_step_rad, const GroundColumns& ground,
                              const std::vector<Eigen::Vector3d>& probe, const Occupancy& occupancy,
                              const std::vector<GridPose>& around) {
    std::vector<GridPose> scored;
    const int yaws = std::max(1, static_cast<int>(std::lround(2.0 * std::numbers::pi / yaw_step_rad)));
    const auto score_at = [&](double x, double y, double yaw) {
      const std::optional<double> ground_z = ground.GroundZ(x, y);
      if (!ground_z) return;
      GridPose pose{x, y, yaw, *ground_z + sensor_above_ground_m, 0};
      pose.score = Score(probe, occupancy, pose);
      scored.push_back(pose);
    };
    if (around.empty()) {
      for (const auto& [column, z] : ground.columns()) {
        const double x = ground.CenterX(column), y = ground.CenterY(column);
        if (!area.contains(Eigen::Vector2d(x, y))) continue;
        for (int k = 0; k < yaws; ++k) score_at(x, y, k * yaw_step_rad);
      }
    } else {
      for (const GridPose& c : around) {
        for (int dx = -1; dx <= 1; ++dx) {
          for (int dy = -1; dy <= 1; ++dy) {
            for (int dk = -1; dk <= 1; ++dk) score_at(c.x + dx * step_m, c.y + dy * step_m, c.yaw + dk * yaw_step_rad);
          }
        }
      }
    }
    out.poses_scored += scored.size();
    return scored;
  };

  const double coarse_step = 2.0 * options_.search_step_m;
  const GroundColumns coarse_ground(points, coarse_step);
  const Occupancy coarse_occupancy(points, 2.0 * options_.search_voxel_m);
  const std::vector<Eigen::Vector3d> coarse_probe = Subsample(levelled, options_.search_points / 2);
  std::vector<GridPose> coarse = grid_poses(coarse_step, 2.0 * options_.search_yaw_step_rad, coarse_ground,
                                            coarse_probe, coarse_occupancy, {});
  if (coarse.empty()) return NotFoundError("map search: no map column with static points in the area");
  coarse = BestDistinct(std::move(coarse), static_cast<size_t>(options_.coarse_candidates), coarse_step,
                        2.0 * options_.search_yaw_step_rad);

  const GroundColumns fine_ground(points, options_.search_step_m);
  const Occupancy fine_occupancy(points, options_.search_voxel_m);
  const std::vector<Eigen::Vector3d> fine_probe = Subsample(levelled, options_.search_points);
  std::vector<GridPose> fine =
      grid_poses(options_.search_step_m, options_.search_yaw_step_rad, fine_ground, fine_probe, fine_occupancy, coarse);
  fine = BestDistinct(std::move(fine), static_cast<size_t>(options_.icp_candidates), options_.distinct_m,
                      options_.distinct_rad);

  for (const GridPose& c : fine) {
    Transform3d initial = Transform3d::Identity();
    initial.linear() = Eigen::AngleAxisd(c.yaw, Eigen::Vector3d::UnitZ()).toRotationMatrix() * R_level;
    initial.translation() = Eigen::Vector3d(c.x, c.y, c.z);
    StatusOr<MapRegistration> registered = RegisterFrom(scan, initial, options_.stages_m, options_.icp);
    if (registered.ok()) out.ranked.push_back(std::move(*registered));
  }
  if (out.ranked.empty()) return NotFoundError("map search: no candidate pose registers");
  SortByStructureFit(&out.ranked);
  out.ranked = Distinct(std::move(out.ranked));
  out.ambiguity = out.ranked.size() > 1 && out.ranked[0].structure_inlier_fraction > 0.0
                      ? out.ranked[1].structure_inlier_fraction / out.ranked[0].structure_inlier_fraction
                      : 0.0;
  return out;
}

}  // namespace mapserver::registration
