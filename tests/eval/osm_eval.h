// `mapeval osm` building blocks (thesis ch. 3.5.3–3.5.5): the real KITTI drive
// 2011_09_30_drive_0028 (OXTS GPS as ground truth) on the real OSM extract of its area, odometry
// derived from the OXTS forward speed and yaw rate with noise and a constant rotational bias,
// SYNTHETIC classified scans (roads within 15 m copied from the map, labels flipped at a chosen
// error rate, ch. 3.5.4), a SYNTHETIC off-road variant (the drive shifted sideways, ch. 3.5.5),
// and runs of a Localizer over the drive with per-frame errors and per-run CPU time.
// Thread-safety: free functions; a run owns its localizer; the field and drive are shared read-only.
#pragma once

#include <cstdint>
#include <random>
#include <string>
#include <vector>

#include "server/core/localization/classified_grid.h"
#include "server/core/localization/distance_field.h"
#include "server/core/localization/geo_projection.h"
#include "server/core/localization/particle_filter.h"
#include "server/core/planning/route_planner.h"
#include "common/status.h"

namespace mapserver::eval {

struct OsmEvalDrive {
  std::string name;
  std::vector<double> t_s;                         // since the first frame
  std::vector<localization::Pose2d> truth_map;     // T_map_base (OXTS position and yaw)
  std::vector<double> vf_mps;                      // forward speed
  std::vector<double> wz_radps;                    // yaw rate
  double duration_s() const { return t_s.empty() ? 0.0 : t_s.back() - t_s.front(); }
};

// Reads an OXTS folder and projects its fixes with `projection` (max_frames 0: all).
StatusOr<OsmEvalDrive> LoadOxtsDrive(const std::string& dir, const localization::GeoProjection& projection,
                                     size_t max_frames);

// SYNTHETIC off-road variant: every pose shifted by offset_left_m to the left of its heading; the
// forward speed becomes that of the parallel curve (vf − offset · wz), the yaw rate is unchanged.
// A drive from an ENU trajectory (readers/enu_trajectory_csv.h) whose frame is `projection`'s
// (the trajectory's own origin): forward speed and yaw rate by central differences of the poses.
StatusOr<OsmEvalDrive> LoadEnuCsvDrive(const std::string& path, size_t max_frames);

// A SYNTHETIC drive along the roads of `graph` (layer `mode`): the A* route between two nodes
// drawn from `seed` whose road length is at least length_m (tries up to 200 pairs, the longest
// route kept), followed at speed_mps and sampled at 10 Hz; yaw along the path, speed and yaw rate
// by central differences. Errors: NOT_FOUND when the layer has no two connected nodes.
StatusOr<OsmEvalDrive> SyntheticRouteDrive(const planning::RoadGraph& graph, planning::TravelMode mode,
                                           double length_m, double speed_mps, uint64_t seed);

OsmEvalDrive OffroadVariant(const OsmEvalDrive& drive, double offset_left_m);

struct OdometryNoise {
  double forward_fraction = 0.03;   // σ of the forward motion, a fraction of it (white)
  double yaw_rate_sigma_radps = 0.02;  // σ of the yaw rate (white)
  double yaw_bias_radps = 0.005;    // constant rotational bias added to the yaw rate
};

// Odometry between consecutive frames from vf and wz (trapezoidal), with noise and bias.
std::vector<localization::OdometryDelta> SimulateOdometry(const OsmEvalDrive& drive, const OdometryNoise& noise,
                                                          uint64_t seed);

struct ScanSimOptions {
  double radius_m = 15.0;          // roads copied within this radius (ch. 3.5.4)
  double cell_size_m = 1.0;
  double road_half_width_m = 3.0;  // a cell is road when its centre is this close to a road
  double error_rate = 0.0;         // probability that a cell's label is flipped (Fig. 3.6)
};

// A SYNTHETIC classified scan at T_map_base from the roads of `roads` (bilinear distances).
localization::ClassifiedGrid SimulateClassifiedScan(const localization::DistanceField& roads,
                                                    const localization::Pose2d& T_map_base,
                                                    const ScanSimOptions& options, std::mt19937_64* rng);

struct OsmRunSpec {
  localization::LocalizerMethod method = localization::LocalizerMethod::kRoadClassification;
  localization::InitMode mode = localization::InitMode::kTracking;
  double error_rate = 0.0;
  uint64_t seed = 1;
};

struct OsmRunResult {
  std::vector<double> error_m;  // per frame, position error of the estimate
  double compute_s = 0.0;       // thread CPU time of Init/Predict/Update/Estimate
  double drive_s = 0.0;
  size_t updates = 0;
  double converge_s = -1.0;     // first time from which the error stays < converge_m; < 0: never
  double first_below_s = -1.0;  // first time the error is < converge_m
  size_t final_particles = 0;
  // The global phase: from the start until the filter first says it converged (its particles
  // agree, PoseEstimate::converged); the whole drive when it never does.
  double global_phase_s = 0.0;          // drive time
  double global_phase_compute_s = 0.0;  // CPU time of the filter calls in it
  size_t max_particles = 0;             // the most particles of any frame
  double mean_particles_global_phase = 0.0;
};

struct OsmRunOptions {
  localization::ParticleFilterOptions filter;
  OdometryNoise odometry;
  ScanSimOptions scan;
  double converge_m = 5.0;
  int update_stride = 1;  // sensor update every n-th frame (prediction on every frame)
  // Global runs: the disc's centre this far from the true first pose, in a direction drawn from
  // the run's seed (0: centred on it, so the particles' mean starts near the truth).
  double global_offset_m = 0.0;
  // Global runs: when not empty, the particles start anywhere in this box (LocalizerInit::area_map)
  // and global_offset_m is not used.
  localization::AreaMap global_area;
};

// One run over `drive`: the simulated odometry and scans use spec.seed; the filter starts around
// the true first pose (tracking: Gaussian; global: disc, its centre global_offset_m away) with
// its own seed.
StatusOr<OsmRunResult> RunOsmLocalization(const OsmEvalDrive& drive,
                                          std::shared_ptr<const localization::DistanceField> field,
                                          const OsmRunSpec& spec, const OsmRunOptions& options);

struct ErrorCurve {
  std::string name;
  std::vector<double> t_s;
  std::vector<double> mean_m;  // mean over runs per frame
};

// Error over time with a log-scale y axis (like Fig. 3.5 / 3.6). Errors: INTERNAL if not written.
Status WriteErrorPlotPng(const std::string& path, const std::string& title, const std::vector<ErrorCurve>& curves);

}  // namespace mapserver::eval
