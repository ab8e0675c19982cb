// Scan-to-map localization (issue 20): a robot's scan registered against the static part of the
// map the server keeps, from a prediction (tracking), or found anywhere in an area of the map
// (global search, for a robot with no prior or only a GNSS fix).
//
// The target is the map's static points (StaticMapView: cell centres of the cells the map holds
// to be static), read around the sensor within max_range_m + target_margin_m into a
// VoxelPointMap, and read again once the sensor has moved refresh_distance_m from the centre of
// the last read, once the map has changed and refresh_frames frames were tracked on the read, and
// at every frame while the read held too few points (the map is still filling); so the map is
// never copied whole, only the part around the robot.
//
// Track: the scan (range-limited, points the robot labelled movable or moving left out, voxelised
// at registration_voxel_m) is registered by ICP (icp.h) from the prediction over
// tracking_stages_m, and where that does not hold coarse to fine over stages_m. It holds when the registration converged, at least min_inlier_fraction of the
// scan's points above its ground lie within inlier_m of the target afterwards, and the correction from the
// prediction is within max_correction_m / max_correction_rad.
//
// Search (global): over x, y on a grid of the area's map columns that hold static points, and
// yaw; z is the column's ground (the lowest static point around it) plus the sensor's height
// above the ground the scan shows (a low percentile of its points' heights, levelled); roll and
// pitch come from the caller (gravity, e.g. the odometry's). Coarse to fine: every pose of a
// grid of 2 search_step_m and 2 search_yaw_step_rad is scored by how many of search_points scan
// points fall into voxels of 2 search_voxel_m that hold static points; the best
// coarse_candidates poses are scored again on the fine grid around them (search_step_m,
// search_yaw_step_rad, search_voxel_m); the best distinct ones (apart by distinct_m or
// distinct_rad) are registered by ICP over stages_m and ranked by the inlier fraction of their points above
// the ground. The caller decides from the
// ranking (see GlobalSearch::ambiguity) and from the frames after it whether it has converged.
// Thread-safety: one instance per robot, used from one thread; the view must allow concurrent
// reads.
#pragma once

#include <Eigen/Geometry>

#include <cstdint>
#include <memory>
#include <optional>
#include <vector>

#include "common/dynamic_probabilities.h"
#include "common/pose.h"
#include "common/scan.h"
#include "common/status.h"
#include "server/core/registration/icp.h"
#include "server/core/registration/voxel_point_map.h"

namespace mapserver::registration {

// The static part of a map, as points in the map frame.
// Thread-safety: implementations allow concurrent calls.
class StaticMapView {
 public:
  virtual ~StaticMapView() = default;
  // The static points inside `box_map`.
  virtual std::vector<Eigen::Vector3d> StaticPoints(const Eigen::AlignedBox3d& box_map) const = 0;
  // A box around everything the map holds; nullopt while it holds nothing.
  virtual std::optional<Eigen::AlignedBox3d> Bounds() const = 0;
  // Changes whenever the map does (0 for a map that never changes).
  virtual uint64_t version() const { return 0; }
};

struct MapLocalizerOptions {
  double min_range_m = 3.0;
  double max_range_m = 80.0;
  double registration_voxel_m = 2.5;
  double target_voxel_m = 1.0;
  int target_points_per_voxel = 20;
  double target_margin_m = 20.0;
  double refresh_distance_m = 20.0;
  // ... or once the map has changed since the last read and this many frames were tracked on it
  // (a robot mapping new ground registers against its newest scans too).
  int refresh_frames = 10;
  // Fewer static points than this around the sensor: the map does not cover the scan.
  size_t min_target_points = 2000;
  // Track registers from the prediction over tracking_stages_m, and where that does not hold
  // over stages_m (what the global search's candidates are registered over too).
  std::vector<double> tracking_stages_m = {0.5};
  std::vector<double> stages_m = {2.0, 1.0, 0.5};
  double inlier_m = 0.5;
  double structure_above_ground_m = 0.5;
  // Of the points above the ground (MapRegistration::structure_inlier_fraction).
  double min_inlier_fraction = 0.4;
  double max_correction_m = 5.0;
  double max_correction_rad = 0.2;
  // Global search.
  // A larger area is not searched (with no prior, the area is the map's bounds: a city-sized map
  // would be read whole at every try); the robot then needs a GNSS fix or a pose.
  double max_search_area_m2 = 500.0 * 500.0;
  double search_step_m = 1.0;
  double search_yaw_step_rad = 0.0872664626;  // 5 degrees
  double search_voxel_m = 1.0;
  int search_points = 300;
  int coarse_candidates = 60;
  int icp_candidates = 6;
  double distinct_m = 4.0;
  double distinct_rad = 0.35;
  // The percentile of the levelled scan's heights taken as its ground.
  double ground_percentile = 0.05;
  IcpOptions icp = DefaultIcp();

  static IcpOptions DefaultIcp() {
    IcpOptions o;
    o.max_iterations = 30;
    o.converged_translation_m = 1e-3;
    o.converged_rotation_rad = 1e-4;
    return o;
  }
};

struct MapRegistration {
  Transform3d T_map_sensor = Transform3d::Identity();
  IcpResult icp;
  double inlier_fraction = 0.0;  // of the registration points, within inlier_m of the target
  // Of the registration points more than structure_above_ground_m above the scan's ground (the
  // ground fits anywhere on a road; walls, poles and kerbs tell places apart).
  double structure_inlier_fraction = 0.0;
  size_t structure_points = 0;
  size_t registration_points = 0;
  size_t target_points = 0;  // static points the target held
};

struct GlobalSearch {
  // Registered candidates, the best (highest structure inlier fraction) first; each apart from the ones
  // before it by distinct_m or distinct_rad.
  std::vector<MapRegistration> ranked;
  size_t poses_scored = 0;  // coarse and fine grid poses
  // The second candidate's structure inlier fraction over the first's (0 with one candidate):
  // near 1, the scan fits two places about equally well.
  double ambiguity = 0.0;
};

class MapLocalizer {
 public:
  MapLocalizer(std::shared_ptr<const StaticMapView> map, MapLocalizerOptions options = {});

  // Registers the scan from `T_map_sensor_predicted`. `probabilities` (empty, or one per point):
  // points more likely movable or moving than static are left out. Errors: NOT_FOUND when the
  // map holds fewer than min_target_points static points around the prediction (it does not
  // cover the scan); FAILED_PRECONDITION when the registration fails or does not hold (the
  // message says which test); INVALID_ARGUMENT for a scan with no point in range.
  StatusOr<MapRegistration> Track(const std::vector<PointXYZI>& points_sensor,
                                  const DynamicProbabilitiesPerPoint& probabilities,
                                  const Transform3d& T_map_sensor_predicted);

  // Searches `area_xy` (the map's bounds when nullopt) for the scan. `R_level_sensor`: the
  // sensor's rotation in a frame whose z is up (its yaw is ignored). Errors: NOT_FOUND when the
  // map holds no static points in the area, the area is larger than max_search_area_m2 or no
  // candidate registers; INVALID_ARGUMENT as Track.
  StatusOr<GlobalSearch> Search(const std::vector<PointXYZI>& points_sensor,
                                const DynamicProbabilitiesPerPoint& probabilities,
                                const Eigen::Matrix3d& R_level_sensor,
                                const std::optional<Eigen::AlignedBox2d>& area_xy);

  const MapLocalizerOptions& options() const { return options_; }

 private:
  std::vector<Eigen::Vector3d> ScanPoints(const std::vector<PointXYZI>& points_sensor,
                                          const DynamicProbabilitiesPerPoint& probabilities) const;
  // Reads the target around `center_map` unless the last read is still good (see above). The
  // number of static points the read returned.
  size_t EnsureTarget(const Eigen::Vector3d& center_map);
  std::vector<Eigen::Vector3d> ReadTarget(const Eigen::AlignedBox3d& box_map);  // the points read
  StatusOr<MapRegistration> RegisterFrom(const std::vector<Eigen::Vector3d>& scan, const Transform3d& initial,
                                         const std::vector<double>& stages_m, const IcpOptions& icp_options) const;
  // OK when `registered` (from `predicted`) passes Track's tests, else which it fails.
  Status Holds(const StatusOr<MapRegistration>& registered, const Transform3d& predicted) const;
  std::vector<MapRegistration> Distinct(std::vector<MapRegistration> registrations) const;

  std::shared_ptr<const StaticMapView> map_;
  MapLocalizerOptions options_;
  VoxelPointMap target_;
  std::optional<Eigen::AlignedBox3d> target_box_;  // what the target was read from
  size_t target_points_ = 0;
  uint64_t target_version_ = 0;  // the map's version at the read
  int tracked_since_read_ = 0;
};

}  // namespace mapserver::registration
