#include "server/core/localization/particle_filter.h"

#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cmath>
#include <limits>
#include <optional>
#include <numeric>
#include <string>

namespace mapserver::localization {
namespace {

constexpr double kPi = 3.14159265358979323846;

double WrapAngle(double a) {
  a = std::fmod(a + kPi, 2.0 * kPi);
  if (a < 0.0) a += 2.0 * kPi;
  return a - kPi;
}

// WrapAngle for an angle that is usually within (−π, π] already: no fmod on the fast path.
double WrapNear(double a) {
  if (a > kPi) a -= 2.0 * kPi;
  if (a <= -kPi) a += 2.0 * kPi;
  return a > kPi || a <= -kPi ? WrapAngle(a) : a;
}

// N(0, 1) draws for the motion model: 4096 samples, standardised, looked up by 12-bit indices of
// a xorshift64* stream (three per 64-bit draw). Motion noise needs the spread, not a
// statistically perfect stream, and std::normal_distribution was most of a prediction's cost.
constexpr size_t kNormalTableBits = 12;
const std::vector<double>& NormalTable() {
  static const std::vector<double> table = [] {
    std::vector<double> t(size_t{1} << kNormalTableBits);
    std::mt19937_64 rng(20261225);
    std::normal_distribution<double> normal(0.0, 1.0);
    double mean = 0.0;
    for (double& v : t) mean += (v = normal(rng));
    mean /= static_cast<double>(t.size());
    double var = 0.0;
    for (double& v : t) var += (v - mean) * (v - mean);
    const double inv_std = 1.0 / std::sqrt(var / static_cast<double>(t.size()));
    for (double& v : t) v = (v - mean) * inv_std;
    return t;
  }();
  return table;
}

uint64_t XorShift64Star(uint64_t* state) {
  uint64_t x = *state;
  x ^= x >> 12;
  x ^= x << 25;
  x ^= x >> 27;
  *state = x;
  return x * 2685821657736338717ull;
}

bool Finite(const Pose2d& p) { return std::isfinite(p.x_m) && std::isfinite(p.y_m) && std::isfinite(p.yaw_rad); }

// Composes a pose with a motion in its own frame.
Pose2d Compose(const Pose2d& a, double dx, double dy, double dyaw) {
  const double c = std::cos(a.yaw_rad), s = std::sin(a.yaw_rad);
  return {a.x_m + c * dx - s * dy, a.y_m + s * dx + c * dy, WrapAngle(a.yaw_rad + dyaw)};
}

}  // namespace

std::string_view LocalizerMethodName(LocalizerMethod method) {
  switch (method) {
    case LocalizerMethod::kRoadClassification: return "ours";
    case LocalizerMethod::kDist2Street: return "dist2street";
    case LocalizerMethod::kChamferPath: return "chamfer";
  }
  return "unknown";
}

StatusOr<LocalizerMethod> ParseLocalizerMethod(std::string_view name) {
  if (name == "ours") return LocalizerMethod::kRoadClassification;
  if (name == "dist2street") return LocalizerMethod::kDist2Street;
  if (name == "chamfer") return LocalizerMethod::kChamferPath;
  return InvalidArgumentError("method: expected ours, dist2street or chamfer, got " + std::string(name));
}

double EffectiveParticles(std::span<const double> weights) {
  double sum_sq = 0.0;
  for (double w : weights) sum_sq += w * w;
  return sum_sq > 0.0 ? 1.0 / sum_sq : 0.0;
}

size_t KldParticleBound(size_t occupied_bins, double epsilon, double z) {
  if (occupied_bins <= 1) return 1;
  const double k1 = static_cast<double>(occupied_bins - 1);
  const double a = 2.0 / (9.0 * k1);
  const double cube = 1.0 - a + std::sqrt(a) * z;
  return static_cast<size_t>(std::ceil(k1 / (2.0 * epsilon) * cube * cube * cube));
}

size_t GlobalStartParticles(double area_m2, const ParticleFilterOptions& o) {
  const double r = o.global_radius_m;
  const double reference_m2 = kPi * r * r;
  const size_t most = std::max(o.global_particles, o.adaptive.max_global_particles);
  if (!(reference_m2 > 0.0) || !(area_m2 > reference_m2)) return o.global_particles;
  const double scaled = static_cast<double>(o.global_particles) * area_m2 / reference_m2;
  return scaled >= static_cast<double>(most) ? most : static_cast<size_t>(std::ceil(scaled));
}

size_t UnconvergedUpdateCells(size_t particles, size_t max_cells, const AdaptiveStartOptions& a) {
  if (a.unconverged_cell_budget == 0 || particles == 0) return max_cells;
  const size_t budget = std::max(a.min_cells, a.unconverged_cell_budget / particles);
  return max_cells == 0 ? budget : std::min(max_cells, budget);
}

std::vector<uint32_t> StochasticUniversalSample(std::span<const double> weights, size_t n, double u0) {
  std::vector<uint32_t> out;
  if (weights.empty() || n == 0) return out;
  out.reserve(n);
  const double step = 1.0 / static_cast<double>(n);
  double cumulative = weights[0];
  size_t i = 0;
  for (size_t k = 0; k < n; ++k) {
    const double pointer = u0 + static_cast<double>(k) * step;
    while (pointer > cumulative && i + 1 < weights.size()) cumulative += weights[++i];
    out.push_back(static_cast<uint32_t>(i));
  }
  return out;
}

PreparedScan RoadSensorModel::Prepare(const ClassifiedGrid& grid, std::mt19937_64* rng, size_t max_cells) const {
  PreparedScan s;
  const size_t total = grid.cells.size();
  std::vector<uint32_t> use(total);
  std::iota(use.begin(), use.end(), 0u);
  if (max_cells > 0 && total > max_cells) {
    // Partial Fisher-Yates: a uniform random subset of max_cells cells.
    for (size_t k = 0; k < max_cells; ++k) {
      std::uniform_int_distribution<size_t> pick(k, total - 1);
      std::swap(use[k], use[pick(*rng)]);
    }
    use.resize(max_cells);
    s.scale = static_cast<double>(total) / static_cast<double>(max_cells);
  }
  const double inv_res = 1.0 / field_->resolution_m();
  for (uint32_t i : use) {
    const RoadCell& c = grid.cells[i];
    const float u = static_cast<float>(c.center_base.x() * inv_res);
    const float v = static_cast<float>(c.center_base.y() * inv_res);
    if (c.is_road()) {
      s.road_u.push_back(u);
      s.road_v.push_back(v);
    } else {
      s.nonroad_u.push_back(u);
      s.nonroad_v.push_back(v);
    }
  }
  return s;
}

double RoadSensorModel::LogLikelihood(const Pose2d& T_map_base, const PreparedScan& scan) const {
  const float* dist = field_->data();
  const int w = field_->width(), h = field_->height();
  const float inv_res = static_cast<float>(1.0 / field_->resolution_m());
  const float d = static_cast<float>(params_.max_dist_m);
  const float gx = static_cast<float>((T_map_base.x_m - field_->origin_map().x())) * inv_res;
  const float gy = static_cast<float>((T_map_base.y_m - field_->origin_map().y())) * inv_res;
  const float c = static_cast<float>(std::cos(T_map_base.yaw_rad));
  const float s = static_cast<float>(std::sin(T_map_base.yaw_rad));
  const float wf = static_cast<float>(w), hf = static_cast<float>(h);
  // min(d, dist) of one cell; cells outside the raster count as far from every road.
  auto clamped = [&](float u, float v) {
    const float fx = gx + c * u - s * v;
    const float fy = gy + s * u + c * v;
    if (!(fx >= 0.f && fy >= 0.f && fx < wf && fy < hf)) return d;
    const float dd = dist[static_cast<size_t>(static_cast<int>(fy)) * static_cast<size_t>(w) +
                          static_cast<size_t>(static_cast<int>(fx))];
    return std::min(d, dd);
  };
  float road = 0.f;
  for (size_t i = 0; i < scan.road_u.size(); ++i) {
    const float e = clamped(scan.road_u[i], scan.road_v[i]);  // eq. 3.5
    road += e * e;
  }
  float nonroad = 0.f;
  for (size_t i = 0; i < scan.nonroad_u.size(); ++i) {
    const float e = d - clamped(scan.nonroad_u[i], scan.nonroad_v[i]);  // eq. 3.6
    nonroad += e * e;
  }
  // eq. 3.7
  return -scan.scale * (params_.road_coeff * static_cast<double>(road) +
                        params_.nonroad_coeff * static_cast<double>(nonroad));
}

ParticleFilter::ParticleFilter(LocalizerMethod method, std::shared_ptr<const DistanceField> field,
                               const ParticleFilterOptions& o)
    : method_(method), field_(std::move(field)), options_(o), sensor_(field_.get(), o.sensor) {}

StatusOr<std::unique_ptr<ParticleFilter>> ParticleFilter::Create(LocalizerMethod method,
                                                                 std::shared_ptr<const DistanceField> field,
                                                                 const ParticleFilterOptions& o) {
  if (field == nullptr || field->empty()) return InvalidArgumentError("field: a built distance field is required");
  if (!(o.sensor.max_dist_m > 0.0)) return InvalidArgumentError("sensor.max_dist_m: must be > 0");
  if (!(o.sensor.road_coeff >= 0.0) || !(o.sensor.nonroad_coeff >= 0.0)) {
    return InvalidArgumentError("sensor.road_coeff / nonroad_coeff: must be >= 0");
  }
  if (!(o.dist2street_sigma_m > 0.0)) return InvalidArgumentError("dist2street_sigma_m: must be > 0");
  if (!(o.chamfer_sigma_m > 0.0)) return InvalidArgumentError("chamfer_sigma_m: must be > 0");
  if (!(o.chamfer_spacing_m > 0.0) || !(o.chamfer_window_m >= o.chamfer_spacing_m)) {
    return InvalidArgumentError("chamfer_spacing_m / chamfer_window_m: need 0 < spacing <= window");
  }
  if (!(o.unconverged_likelihood_scale > 0.0 && o.unconverged_likelihood_scale <= 1.0)) {
    return InvalidArgumentError("unconverged_likelihood_scale: must be in (0, 1]");
  }
  if (o.tracking_particles == 0 || o.global_particles == 0) {
    return InvalidArgumentError("tracking_particles / global_particles: must be > 0");
  }
  if (!(o.resample_neff_fraction > 0.0 && o.resample_neff_fraction <= 1.0)) {
    return InvalidArgumentError("resample_neff_fraction: must be in (0, 1]");
  }
  const AdaptiveStartOptions& a = o.adaptive;
  if (!std::isfinite(a.init_max_road_distance_m)) {
    return InvalidArgumentError("adaptive.init_max_road_distance_m: must be finite");
  }
  if (a.kld_sampling && !(a.kld_epsilon > 0.0 && a.kld_z >= 0.0 && a.kld_bin_xy_m > 0.0 && a.kld_bin_yaw_rad > 0.0)) {
    return InvalidArgumentError("adaptive.kld_epsilon / kld_bin_xy_m / kld_bin_yaw_rad: must be > 0, kld_z >= 0");
  }
  if (a.min_cells == 0) return InvalidArgumentError("adaptive.min_cells: must be > 0");
  if (a.unconverged_update_every == 0) return InvalidArgumentError("adaptive.unconverged_update_every: must be > 0");
  if (!(a.road_aligned_fraction >= 0.0 && a.road_aligned_fraction <= 1.0) || !(a.road_yaw_sigma_rad >= 0.0)) {
    return InvalidArgumentError("adaptive.road_aligned_fraction: must be in [0, 1], road_yaw_sigma_rad >= 0");
  }
  const MotionNoise& m = o.motion;
  for (double v : {m.forward_per_m, m.lateral_per_m, m.yaw_per_rad, m.yaw_per_m, m.min_xy_m, m.min_yaw_rad}) {
    if (!(v >= 0.0)) return InvalidArgumentError("motion: noise parameters must be >= 0");
  }
  return std::unique_ptr<ParticleFilter>(new ParticleFilter(method, std::move(field), o));
}

StatusOr<std::unique_ptr<Localizer>> MakeLocalizer(LocalizerMethod method, std::shared_ptr<const DistanceField> field,
                                                   const ParticleFilterOptions& options) {
  StatusOr<std::unique_ptr<ParticleFilter>> pf = ParticleFilter::Create(method, std::move(field), options);
  if (!pf.ok()) return pf.status();
  return std::unique_ptr<Localizer>(std::move(*pf));
}

Status ParticleFilter::Init(const LocalizerInit& init) {
  if (!Finite(init.pose)) return InvalidArgumentError("pose: must be finite");
  const bool global = init.mode == InitMode::kGlobal;
  const double sigma_xy = init.sigma_xy_m >= 0.0 ? init.sigma_xy_m : options_.tracking_sigma_xy_m;
  const double sigma_yaw = init.sigma_yaw_rad >= 0.0 ? init.sigma_yaw_rad : options_.tracking_sigma_yaw_rad;
  const double radius = init.radius_m >= 0.0 ? init.radius_m : options_.global_radius_m;
  if (!std::isfinite(sigma_xy) || !std::isfinite(sigma_yaw) || !std::isfinite(radius)) {
    return InvalidArgumentError("sigma_xy_m / sigma_yaw_rad / radius_m: must be finite");
  }
  if (!(std::isfinite(init.area_map.min_x_m) && std::isfinite(init.area_map.min_y_m) &&
        std::isfinite(init.area_map.max_x_m) && std::isfinite(init.area_map.max_y_m))) {
    return InvalidArgumentError("area_map: must be finite");
  }
  const bool in_box = global && !init.area_map.empty();
  const size_t n = init.num_particles > 0 ? init.num_particles
                   : global ? GlobalStartParticles(in_box ? init.area_map.area_m2() : kPi * radius * radius,
                                                   options_)
                            : options_.tracking_particles;
  rng_.seed(init.seed);
  noise_state_ = init.seed * 0x9E3779B97F4A7C15ull + 0x632BE59BD9B4E019ull;
  if (noise_state_ == 0) noise_state_ = 1;  // xorshift's one fixed point
  x_.resize(n);
  y_.resize(n);
  yaw_.resize(n);
  ResetWeights(n);
  std::normal_distribution<double> normal(0.0, 1.0);
  std::uniform_real_distribution<double> uniform(0.0, 1.0);
  // A global draw: uniform over the box or the disc (radius ∝ sqrt(u)).
  auto draw_area = [&]() -> Eigen::Vector2d {
    if (in_box) {
      const AreaMap& b = init.area_map;
      return {b.min_x_m + (b.max_x_m - b.min_x_m) * uniform(rng_), b.min_y_m + (b.max_y_m - b.min_y_m) * uniform(rng_)};
    }
    const double r = radius * std::sqrt(uniform(rng_));
    const double a = 2.0 * kPi * uniform(rng_);
    return {init.pose.x_m + r * std::cos(a), init.pose.y_m + r * std::sin(a)};
  };
  // Near a road only (AdaptiveStartOptions::init_max_road_distance_m), by rejection; an area
  // with no such point after many draws is sampled uniformly.
  const double near_road_m = options_.adaptive.init_max_road_distance_m;
  const size_t max_draws = 200 * n;
  size_t draws = 0;
  for (size_t i = 0; i < n; ++i) {
    if (global) {
      Eigen::Vector2d p = draw_area();
      while (near_road_m > 0.0 && draws < max_draws && static_cast<double>(field_->NearestM(p)) > near_road_m) {
        ++draws;
        p = draw_area();
      }
      x_[i] = p.x();
      y_[i] = p.y();
      const std::optional<double> road_heading =
          near_road_m > 0.0 && uniform(rng_) < options_.adaptive.road_aligned_fraction ? field_->RoadHeadingRad(p)
                                                                                       : std::nullopt;
      yaw_[i] = road_heading ? WrapAngle(*road_heading + (uniform(rng_) < 0.5 ? 0.0 : kPi) +
                                         options_.adaptive.road_yaw_sigma_rad * normal(rng_))
                             : WrapAngle(2.0 * kPi * uniform(rng_));
    } else {
      x_[i] = init.pose.x_m + sigma_xy * normal(rng_);
      y_[i] = init.pose.y_m + sigma_xy * normal(rng_);
      yaw_[i] = WrapAngle(init.pose.yaw_rad + sigma_yaw * normal(rng_));
    }
  }
  path_odom_.clear();
  path_odom_.push_back(Eigen::Vector2d::Zero());
  T_odom_base_ = Pose2d{};
  since_path_point_m_ = 0.0;
  resample_count_ = 0;
  unweighed_scans_ = 0;
  converged_ = SpreadBelow(weights_, options_.converged_std_m);
  initialized_ = true;
  return Status::Ok();
}

Status ParticleFilter::Predict(const OdometryDelta& u) {
  if (!initialized_) return FailedPreconditionError("Predict before Init");
  if (!std::isfinite(u.dx_m) || !std::isfinite(u.dy_m) || !std::isfinite(u.dyaw_rad)) {
    return InvalidArgumentError("odometry: dx_m, dy_m, dyaw_rad must be finite");
  }
  const MotionNoise& m = options_.motion;
  const double dist = std::hypot(u.dx_m, u.dy_m);
  const double s_fwd = std::max(m.min_xy_m, m.forward_per_m * dist);
  const double s_lat = std::max(m.min_xy_m, m.lateral_per_m * dist);
  const double s_yaw = std::max(m.min_yaw_rad, m.yaw_per_rad * std::abs(u.dyaw_rad) + m.yaw_per_m * dist);
  const double* normal = NormalTable().data();
  constexpr uint64_t kMask = (uint64_t{1} << kNormalTableBits) - 1;
  for (size_t i = 0; i < x_.size(); ++i) {
    const uint64_t r = XorShift64Star(&noise_state_);
    const double dx = u.dx_m + s_fwd * normal[r >> (64 - kNormalTableBits)];
    const double dy = u.dy_m + s_lat * normal[(r >> (64 - 2 * kNormalTableBits)) & kMask];
    // Half the rotation before the translation, half after (midpoint integration).
    const double dyaw = u.dyaw_rad + s_yaw * normal[(r >> (64 - 3 * kNormalTableBits)) & kMask];
    const double mid = yaw_[i] + 0.5 * dyaw;
    const double c = std::cos(mid), s = std::sin(mid);
    x_[i] += c * dx - s * dy;
    y_[i] += s * dx + c * dy;
    yaw_[i] = WrapNear(yaw_[i] + dyaw);
  }
  T_odom_base_ = Compose(T_odom_base_, u.dx_m, u.dy_m, u.dyaw_rad);
  since_path_point_m_ += dist;
  if (since_path_point_m_ >= options_.chamfer_spacing_m) {
    path_odom_.emplace_back(T_odom_base_.x_m, T_odom_base_.y_m);
    since_path_point_m_ = 0.0;
    const size_t keep = static_cast<size_t>(options_.chamfer_window_m / options_.chamfer_spacing_m) + 1;
    if (path_odom_.size() > keep) path_odom_.erase(path_odom_.begin(), path_odom_.end() - static_cast<std::ptrdiff_t>(keep));
  }
  return Status::Ok();
}

Status ParticleFilter::Update(const ClassifiedGrid& grid) {
  if (!initialized_) return FailedPreconditionError("Update before Init");
  const size_t n = x_.size();
  // Tempering of the scan likelihood while not converged (see
  // ParticleFilterOptions::unconverged_likelihood_scale); the baselines keep their own σ.
  double k = method_ != LocalizerMethod::kRoadClassification || converged_ ? 1.0
                                                                           : options_.unconverged_likelihood_scale;
  switch (method_) {
    case LocalizerMethod::kRoadClassification: {
      if (!(grid.cell_size_m > 0.0)) return InvalidArgumentError("grid.cell_size_m: must be > 0");
      for (const RoadCell& c : grid.cells) {
        if (!c.center_base.allFinite() || !std::isfinite(c.p_road)) {
          return InvalidArgumentError("grid.cells: center_base and p_road must be finite");
        }
      }
      if (grid.cells.empty()) return Status::Ok();  // nothing observed: no information
      // Unconverged: every n-th scan is weighed, n times as strongly (AdaptiveStartOptions).
      if (!converged_ && options_.adaptive.unconverged_update_every > 1) {
        if (++unweighed_scans_ < options_.adaptive.unconverged_update_every) return Status::Ok();
        k *= static_cast<double>(unweighed_scans_);
      }
      unweighed_scans_ = 0;
      // While unconverged, the cells per update are bounded by the cell budget.
      const PreparedScan scan =
          converged_ ? sensor_.Prepare(grid, &rng_)
                     : sensor_.Prepare(grid, &rng_, UnconvergedUpdateCells(n, options_.sensor.max_cells, options_.adaptive));
      for (size_t i = 0; i < n; ++i) log_w_[i] += k * sensor_.LogLikelihood({x_[i], y_[i], yaw_[i]}, scan);
      break;
    }
    case LocalizerMethod::kDist2Street: {
      const double inv_sigma = 1.0 / options_.dist2street_sigma_m;
      for (size_t i = 0; i < n; ++i) {
        log_w_[i] -= inv_sigma * static_cast<double>(field_->NearestM({x_[i], y_[i]}));
      }
      break;
    }
    case LocalizerMethod::kChamferPath: {
      // Path points relative to the current odometry pose (base frame), then per particle.
      const double c0 = std::cos(T_odom_base_.yaw_rad), s0 = std::sin(T_odom_base_.yaw_rad);
      std::vector<Eigen::Vector2d> path_base;
      path_base.reserve(path_odom_.size() + 1);
      path_base.emplace_back(0.0, 0.0);
      for (const Eigen::Vector2d& p : path_odom_) {
        const double dx = p.x() - T_odom_base_.x_m, dy = p.y() - T_odom_base_.y_m;
        path_base.emplace_back(c0 * dx + s0 * dy, -s0 * dx + c0 * dy);
      }
      const double inv = 1.0 / (options_.chamfer_sigma_m * static_cast<double>(path_base.size()));
      for (size_t i = 0; i < n; ++i) {
        const double c = std::cos(yaw_[i]), s = std::sin(yaw_[i]);
        double sum = 0.0;
        for (const Eigen::Vector2d& q : path_base) {
          sum += static_cast<double>(
              field_->NearestM({x_[i] + c * q.x() - s * q.y(), y_[i] + s * q.x() + c * q.y()}));
        }
        log_w_[i] -= sum * inv;
      }
      break;
    }
  }
  NormalizeLogWeights();
  const std::vector<double>& w = weights_;
  converged_ = SpreadBelow(w, options_.converged_std_m);
  if (EffectiveParticles(w) < options_.resample_neff_fraction * static_cast<double>(n)) {
    size_t target = n;
    if (converged_) {
      if (options_.shrink_when_converged && n > options_.tracking_particles) target = options_.tracking_particles;
    } else if (options_.adaptive.kld_sampling) {
      target = KldResampleSize(w);
    }
    Resample(target);
  }
  return Status::Ok();
}

bool ParticleFilter::SpreadBelow(const std::vector<double>& w, double std_m) const {
  double mx = 0.0, my = 0.0;
  for (size_t i = 0; i < w.size(); ++i) {
    mx += w[i] * x_[i];
    my += w[i] * y_[i];
  }
  double a = 0.0, b = 0.0, c = 0.0;
  for (size_t i = 0; i < w.size(); ++i) {
    const double dx = x_[i] - mx, dy = y_[i] - my;
    a += w[i] * dx * dx;
    b += w[i] * dx * dy;
    c += w[i] * dy * dy;
  }
  // Largest eigenvalue of [[a, b], [b, c]].
  const double max_var = 0.5 * (a + c) + std::sqrt(0.25 * (a - c) * (a - c) + b * b);
  return std::sqrt(std::max(0.0, max_var)) < std_m;
}

size_t ParticleFilter::KldResampleSize(const std::vector<double>& w) {
  // The bins the resampled set would occupy: those of the particles SUS draws at the current size.
  std::uniform_real_distribution<double> u(0.0, 1.0 / static_cast<double>(w.size()));
  const std::vector<uint32_t> idx = StochasticUniversalSample(w, w.size(), u(rng_));
  const AdaptiveStartOptions& a = options_.adaptive;
  std::vector<uint64_t> bins;
  bins.reserve(idx.size());
  const auto cell = [](double v, double size) {
    return static_cast<uint64_t>(static_cast<int64_t>(std::floor(v / size)) & 0x1FFFFF);
  };
  uint32_t last = std::numeric_limits<uint32_t>::max();
  for (uint32_t i : idx) {
    if (i == last) continue;  // SUS indices are sorted: a particle drawn again is in its bin
    last = i;
    bins.push_back(cell(x_[i], a.kld_bin_xy_m) << 42 | cell(y_[i], a.kld_bin_xy_m) << 21 |
                   cell(yaw_[i] + kPi, a.kld_bin_yaw_rad));
  }
  std::sort(bins.begin(), bins.end());
  const size_t k = static_cast<size_t>(std::unique(bins.begin(), bins.end()) - bins.begin());
  const size_t bound = KldParticleBound(k, a.kld_epsilon, a.kld_z);
  const size_t hi = std::max({options_.global_particles, options_.tracking_particles, w.size()});
  return std::clamp(bound, options_.tracking_particles, hi);
}

void ParticleFilter::NormalizeLogWeights() {
  const double mx = *std::max_element(log_w_.begin(), log_w_.end());
  for (double& l : log_w_) l -= mx;
  weights_.resize(log_w_.size());
  double sum = 0.0;
  for (size_t i = 0; i < weights_.size(); ++i) sum += (weights_[i] = std::exp(log_w_[i]));
  for (double& v : weights_) v /= sum;
}

void ParticleFilter::ResetWeights(size_t n) {
  log_w_.assign(n, 0.0);
  weights_.assign(n, 1.0 / static_cast<double>(n));
}

void ParticleFilter::Resample(size_t n) {
  const std::vector<double>& w = weights_;
  std::uniform_real_distribution<double> u(0.0, 1.0 / static_cast<double>(n));
  const std::vector<uint32_t> idx = StochasticUniversalSample(w, n, u(rng_));
  std::vector<double> nx(n), ny(n), nyaw(n);
  for (size_t k = 0; k < n; ++k) {
    nx[k] = x_[idx[k]];
    ny[k] = y_[idx[k]];
    nyaw[k] = yaw_[idx[k]];
  }
  x_ = std::move(nx);
  y_ = std::move(ny);
  yaw_ = std::move(nyaw);
  ResetWeights(n);
  ++resample_count_;
}

StatusOr<PoseEstimate> ParticleFilter::Estimate() const {
  if (!initialized_) return FailedPreconditionError("Estimate before Init");
  const std::vector<double>& w = weights_;
  PoseEstimate e;
  double mx = 0.0, my = 0.0, sc = 0.0, ss = 0.0;
  for (size_t i = 0; i < w.size(); ++i) {
    mx += w[i] * x_[i];
    my += w[i] * y_[i];
    sc += w[i] * std::cos(yaw_[i]);
    ss += w[i] * std::sin(yaw_[i]);
  }
  const double myaw = std::atan2(ss, sc);
  double cxx = 0.0, cxy = 0.0, cyy = 0.0, cxa = 0.0, cya = 0.0, caa = 0.0;
  for (size_t i = 0; i < w.size(); ++i) {
    const double dx = x_[i] - mx, dy = y_[i] - my, da = WrapNear(yaw_[i] - myaw);
    cxx += w[i] * dx * dx;
    cxy += w[i] * dx * dy;
    cyy += w[i] * dy * dy;
    cxa += w[i] * dx * da;
    cya += w[i] * dy * da;
    caa += w[i] * da * da;
  }
  Eigen::Matrix3d cov;
  cov << cxx, cxy, cxa, cxy, cyy, cya, cxa, cya, caa;
  e.T_map_base = {mx, my, myaw};
  e.covariance = cov;
  const Eigen::SelfAdjointEigenSolver<Eigen::Matrix2d> eig(cov.topLeftCorner<2, 2>());
  e.converged = std::sqrt(std::max(0.0, eig.eigenvalues().maxCoeff())) < options_.converged_std_m;
  e.num_particles = w.size();
  e.n_eff = EffectiveParticles(w);
  return e;
}

}  // namespace mapserver::localization
