// Monte Carlo localization on a road network (thesis ch. 3.3): particles (x, y, yaw) in the map
// frame, an odometry motion model, resampling only when N_eff < N·fraction (eq. 3.1, fraction 1/2)
// by stochastic universal sampling, and one of three weightings:
//   kRoadClassification ("ours", eq. 3.3–3.7): classified cells against the distance field;
//   kDist2Street (ch. 3.5.1): w = exp(−dist(particle, road) / σ);
//   kChamferPath ("OpenSlamLike", ch. 3.5.2): the recent odometry path, ending at the particle,
//       scored by its mean distance to the roads (a chamfer match).
// Speed: the grid's cell offsets are computed once per update in raster units and looked up in
// the distance field raster directly (nearest cell); a grid with more than
// SensorModelParams::max_cells cells is randomly subsampled per update and its log-likelihood
// scaled by cells/used, so the weighting keeps its magnitude. The motion noise comes from a
// table of normal samples indexed by a xorshift stream, and the normalised weights are kept
// beside the log-weights, so prediction and estimate cost a few ns a particle.
// Global starts are adaptive (AdaptiveStartOptions): near and along roads, sized by the area,
// KLD-sampled while the belief is spread, with a bounded cost per update.
// Thread-safety: a ParticleFilter is not thread-safe (one per robot); the DistanceField it holds
// is shared read-only.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <memory>
#include <random>
#include <span>
#include <string_view>
#include <vector>

#include "server/core/localization/classified_grid.h"
#include "server/core/localization/distance_field.h"
#include "server/core/localization/localizer.h"
#include "common/status.h"

namespace mapserver::localization {

// Odometry motion model: per step the measured delta plus zero-mean Gaussian noise with these
// standard deviations (proportional to the travelled distance / rotation, plus a floor).
struct MotionNoise {
  double forward_per_m = 0.10;     // σ of the forward motion per metre travelled
  double lateral_per_m = 0.05;     // σ of the sideways motion per metre travelled
  double yaw_per_rad = 0.05;       // σ of the rotation per radian turned
  double yaw_per_m = 0.005;        // σ of the rotation per metre travelled [rad/m]
  double min_xy_m = 0.05;          // floors per step
  double min_yaw_rad = 0.005;
};

// Sensor model of eq. 3.3–3.7. The log-likelihood of a scan at a pose is
//   −road_coeff · Σ_road min(d, dist)² − nonroad_coeff · Σ_nonroad (d − min(d, dist))²,
// i.e. road_coeff = 1/σ1², nonroad_coeff = 1/σ2² of eq. 3.7.
// Note: the thesis prints 1/σ1 = 0.0003 and 1/σ2 = 0.00015 (ch. 3.5.3) and says that larger σ
// make the distribution more peaked, i.e. its σ multiplies the squared error; we read its numbers
// as these coefficients of the squared error (eq. 3.7 with 1/σ² = 0.0003 would be ~1e-7). Our
// defaults keep the thesis's ratio 2:1 at ten times its scale; while the filter has not converged
// they are tempered (ParticleFilterOptions::unconverged_likelihood_scale).
struct SensorModelParams {
  double max_dist_m = 10.0;     // d
  double road_coeff = 0.003;     // 1/σ1² [1/m²]
  double nonroad_coeff = 0.0015; // 1/σ2² [1/m²]
  size_t max_cells = 256;       // subsample larger grids per update (0: use every cell)
};

// The adaptive global start (issue 20): where the particles start, how many there are while the
// belief is spread, and what one update may cost.
struct AdaptiveStartOptions {
  // Global starts draw particles only where the distance field has a road of its layers within
  // this distance (the robot is on a road or beside one, ch. 3.5.5: 8 m off-road); where the
  // area holds no such point the draw is uniform. <= 0: uniform over the whole area.
  double init_max_road_distance_m = 20.0;
  // Of those particles, this fraction starts along the closest road (DistanceField::RoadHeadingRad,
  // either way, with road_yaw_sigma_rad of noise), the rest at any yaw: robots drive along roads,
  // so the yaw's search space shrinks from 2π to two narrow bands.
  double road_aligned_fraction = 0.8;
  double road_yaw_sigma_rad = 0.1;
  // KLD-sampling (D. Fox, 2003): a resampling of an unconverged filter draws as many particles as
  // bound the Kullback-Leibler divergence between the particle belief and the true one by
  // kld_epsilon with probability 1 − δ (kld_z: the standard normal's upper 1 − δ quantile), k
  // counted as the bins of kld_bin_xy_m × kld_bin_xy_m × kld_bin_yaw_rad the resampled particles
  // occupy; clamped to [tracking_particles, global_particles]. false: the size is kept.
  bool kld_sampling = true;
  double kld_epsilon = 0.05;
  double kld_z = 2.326;  // δ = 0.01
  double kld_bin_xy_m = 2.0;
  double kld_bin_yaw_rad = 0.175;  // 10°
  // Cost bound of an unconverged update of kRoadClassification: scan cells per update are cut so
  // that particles × cells stays at or below this (at least min_cells; the log-likelihood is
  // scaled by cells/used as for max_cells). 0: no bound. The default is what 2000 tracking
  // particles cost at SensorModelParams::max_cells 256.
  size_t unconverged_cell_budget = 512000;
  size_t min_cells = 32;
  // kRoadClassification while unconverged: only every n-th scan is weighed, with n times the
  // tempered scale. Scans 0.1 s apart overlap almost wholly, so the evidence per second stays the
  // same at 1/n of the sensor model's cost. 1: every scan.
  size_t unconverged_update_every = 2;
  // A global start over a larger area than the default disc (π · global_radius_m²) draws
  // proportionally more than global_particles, up to this many (GlobalStartParticles).
  size_t max_global_particles = 50000;
};

struct ParticleFilterOptions {
  MotionNoise motion;
  SensorModelParams sensor;
  double dist2street_sigma_m = 10.0;  // Dist2Street: w = exp(−dist / σ) per update
  double chamfer_sigma_m = 5.0;       // chamfer: w = exp(−mean path distance / σ) per update
  double chamfer_window_m = 100.0;    // odometry path kept for the chamfer match
  double chamfer_spacing_m = 2.0;     // path point spacing
  size_t tracking_particles = 2000;
  size_t global_particles = 20000;
  double tracking_sigma_xy_m = 20.0;
  double tracking_sigma_yaw_rad = 0.15;
  double global_radius_m = 250.0;
  double resample_neff_fraction = 0.5;  // resample when N_eff < N · this (eq. 3.1: 1/2)
  double converged_std_m = 3.0;         // PoseEstimate::converged bound
  // kRoadClassification only: while the particles have not converged (PoseEstimate::converged
  // false) the scan log-likelihood of every update is multiplied by this factor (tempering).
  // Consecutive scans at 10 Hz overlap almost completely and are not independent; counting each
  // at full strength made a global start (20000 particles in 250 m) commit to a wrong mode within
  // ~50 m of travel on the real KITTI drive (0 of 2 runs converged; 0.003: 6 of 6, `mapeval osm`).
  double unconverged_likelihood_scale = 0.003;
  // Once converged, resampling draws only tracking_particles (a global start shrinks to the
  // tracking size instead of paying for 20000 particles all the way).
  bool shrink_when_converged = true;
  AdaptiveStartOptions adaptive;
};

enum class LocalizerMethod { kRoadClassification, kDist2Street, kChamferPath };

// "ours", "dist2street", "chamfer".
std::string_view LocalizerMethodName(LocalizerMethod method);
StatusOr<LocalizerMethod> ParseLocalizerMethod(std::string_view name);

// N_eff = 1 / Σ w² (eq. 3.1) of normalised weights.
double EffectiveParticles(std::span<const double> weights);

// Particles of the KLD-sampling bound for a belief that occupies k bins (D. Fox, 2003):
// (k − 1)/(2ε) · (1 − 2/(9(k − 1)) + sqrt(2/(9(k − 1))) · z)³, rounded up; 1 for k <= 1.
size_t KldParticleBound(size_t occupied_bins, double epsilon, double z);

// Particles of a global start over area_m2 (LocalizerInit::num_particles 0): global_particles
// for the default disc or less, proportionally more for a larger area, at most
// adaptive.max_global_particles.
size_t GlobalStartParticles(double area_m2, const ParticleFilterOptions& options);

// Scan cells of one update of an unconverged filter with `particles` particles under
// AdaptiveStartOptions::unconverged_cell_budget (max_cells: SensorModelParams::max_cells, 0: all).
size_t UnconvergedUpdateCells(size_t particles, size_t max_cells, const AdaptiveStartOptions& adaptive);

// Stochastic universal sampling: n indices drawn from the normalised `weights` with one random
// offset u0 ∈ [0, 1/n) and n equally spaced pointers. Every particle with weight ≥ 1/n is drawn
// at least once (floor(n·w) or more times).
std::vector<uint32_t> StochasticUniversalSample(std::span<const double> weights, size_t n, double u0);

// A classified grid prepared for many poses: offsets in raster units, split by class.
struct PreparedScan {
  std::vector<float> road_u, road_v;        // cell centres in the base frame / resolution
  std::vector<float> nonroad_u, nonroad_v;
  double scale = 1.0;                       // cells / used (subsampling)
};

class RoadSensorModel {
 public:
  // `field` must outlive the model.
  RoadSensorModel(const DistanceField* field, const SensorModelParams& params) : field_(field), params_(params) {}

  // Uses every cell when max_cells is 0 or the grid is small; otherwise max_cells random ones.
  PreparedScan Prepare(const ClassifiedGrid& grid, std::mt19937_64* rng) const {
    return Prepare(grid, rng, params_.max_cells);
  }
  // The same with another cell bound (0: every cell).
  PreparedScan Prepare(const ClassifiedGrid& grid, std::mt19937_64* rng, size_t max_cells) const;
  // Log-likelihood of eq. 3.7 (up to a constant) of the scan at T_map_base.
  double LogLikelihood(const Pose2d& T_map_base, const PreparedScan& scan) const;

 private:
  const DistanceField* field_;
  SensorModelParams params_;
};

class ParticleFilter final : public Localizer {
 public:
  // Errors: INVALID_ARGUMENT for a missing/empty field or non-positive options.
  static StatusOr<std::unique_ptr<ParticleFilter>> Create(LocalizerMethod method,
                                                          std::shared_ptr<const DistanceField> field,
                                                          const ParticleFilterOptions& options = {});

  Status Init(const LocalizerInit& init) override;
  Status Predict(const OdometryDelta& odometry) override;
  Status Update(const ClassifiedGrid& grid) override;
  StatusOr<PoseEstimate> Estimate() const override;
  std::string_view Name() const override { return LocalizerMethodName(method_); }

  // Read-only views for tests and visualisation.
  size_t size() const { return x_.size(); }
  std::span<const double> x_m() const { return x_; }
  std::span<const double> y_m() const { return y_; }
  std::span<const double> yaw_rad() const { return yaw_; }
  std::vector<double> NormalizedWeights() const { return weights_; }
  size_t resample_count() const { return resample_count_; }
  // Whether the particles agreed after the last Update (or Init): the spread is below
  // converged_std_m. Until then a global start is in its global phase.
  bool converged() const { return converged_; }

 private:
  ParticleFilter(LocalizerMethod method, std::shared_ptr<const DistanceField> field, const ParticleFilterOptions& o);

  void Resample(size_t n);
  // The size of the next resampling of an unconverged filter (AdaptiveStartOptions::kld_sampling).
  size_t KldResampleSize(const std::vector<double>& normalized_weights);
  // Shifts the log-weights to a maximum of 0 and recomputes weights_.
  void NormalizeLogWeights();
  // n particles of equal weight.
  void ResetWeights(size_t n);
  // Whether the weighted position spread (largest standard deviation) is below std_m.
  bool SpreadBelow(const std::vector<double>& normalized_weights, double std_m) const;

  LocalizerMethod method_;
  std::shared_ptr<const DistanceField> field_;
  ParticleFilterOptions options_;
  RoadSensorModel sensor_;
  std::mt19937_64 rng_;
  bool initialized_ = false;
  // Particles (structure of arrays) and their log-weights (max normalised to 0).
  std::vector<double> x_, y_, yaw_, log_w_;
  std::vector<double> weights_;  // normalised exp(log_w_), kept with log_w_
  uint64_t noise_state_ = 1;     // the motion noise's xorshift64* state
  size_t unweighed_scans_ = 0;   // scans since the last weighed one (unconverged_update_every)
  size_t resample_count_ = 0;
  bool converged_ = false;  // spread after the last Update (or Init)
  // Odometry path for the chamfer match: points in the odom frame, newest last, and the current
  // odometry pose T_odom_base.
  std::vector<Eigen::Vector2d> path_odom_;
  Pose2d T_odom_base_;
  double since_path_point_m_ = 0.0;
};

// The Localizer of `method` (see ParticleFilter::Create).
StatusOr<std::unique_ptr<Localizer>> MakeLocalizer(LocalizerMethod method, std::shared_ptr<const DistanceField> field,
                                                   const ParticleFilterOptions& options = {});

}  // namespace mapserver::localization
