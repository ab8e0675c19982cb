// The particle filter of thesis ch. 3.3: sensor model (eq. 3.3–3.7) on a constructed junction,
// N_eff (eq. 3.1) and stochastic universal sampling, the estimate, and tracking on a SYNTHETIC
// drive through a constructed road network.
#include "server/core/localization/particle_filter.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <random>

namespace mapserver::localization {
namespace {

constexpr double kPi = 3.14159265358979323846;
using Roads = std::vector<std::vector<Eigen::Vector2d>>;

std::shared_ptr<const DistanceField> Field(const Roads& roads, double margin_m = 40.0) {
  DistanceFieldOptions o;
  o.margin_m = margin_m;
  StatusOr<DistanceField> f = DistanceField::BuildFromPolylines(roads, o);
  EXPECT_TRUE(f.ok()) << f.status().ToString();
  return std::make_shared<const DistanceField>(std::move(*f));
}

// A perfectly classified grid (1 m cells within radius_m) at T_map_base: a cell is road when
// its centre lies within half_width_m of a road (exact distance).
ClassifiedGrid SimulateGrid(const Roads& roads, const Pose2d& T_map_base, double radius_m = 15.0,
                            double half_width_m = 3.0) {
  ClassifiedGrid g;
  const double c = std::cos(T_map_base.yaw_rad), s = std::sin(T_map_base.yaw_rad);
  const int r = static_cast<int>(radius_m);
  for (int iy = -r; iy <= r; ++iy) {
    for (int ix = -r; ix <= r; ++ix) {
      const Eigen::Vector2d b(ix, iy);
      if (b.norm() > radius_m) continue;
      const Eigen::Vector2d m(T_map_base.x_m + c * b.x() - s * b.y(), T_map_base.y_m + s * b.x() + c * b.y());
      g.cells.push_back({b, DistanceToPolylinesM(m, roads) <= half_width_m ? 1.f : 0.f});
    }
  }
  return g;
}

double WrapAngle(double a) { return std::remainder(a, 2.0 * kPi); }

TEST(RoadSensorModelTest, RanksTheTruePoseAboveShiftedAndRotatedOnesAtAJunction) {
  // A T-junction: a through road along y = 0 and a side road north along x = 0.
  const Roads roads = {{{-100.0, 0.0}, {100.0, 0.0}}, {{0.0, 0.0}, {0.0, 100.0}}};
  const auto field = Field(roads);
  SensorModelParams params;
  params.max_cells = 0;  // every cell
  RoadSensorModel model(field.get(), params);
  std::mt19937_64 rng(1);
  for (const Pose2d truth : {Pose2d{4.0, -1.5, 0.2}, Pose2d{-6.0, 8.0, 1.9}, Pose2d{1.0, 6.0, -1.4}}) {
    const ClassifiedGrid grid = SimulateGrid(roads, truth);
    const PreparedScan scan = model.Prepare(grid, &rng);
    EXPECT_EQ(scan.road_u.size() + scan.nonroad_u.size(), grid.cells.size());
    EXPECT_GT(scan.road_u.size(), 50u);
    EXPECT_GT(scan.nonroad_u.size(), 200u);
    const double best = model.LogLikelihood(truth, scan);
    for (double shift : {-6.0, -3.0, -1.5, 1.5, 3.0, 6.0}) {
      for (const auto& [dx, dy] : {std::pair{shift, 0.0}, std::pair{0.0, shift}, std::pair{shift, shift}}) {
        const Pose2d p{truth.x_m + dx, truth.y_m + dy, truth.yaw_rad};
        EXPECT_LT(model.LogLikelihood(p, scan), best) << "truth " << truth.x_m << ", " << truth.y_m << " shift " << dx << ", " << dy;
      }
    }
    for (double rot : {-0.5, -0.2, -0.1, 0.1, 0.2, 0.5, kPi / 2}) {
      const Pose2d p{truth.x_m, truth.y_m, truth.yaw_rad + rot};
      EXPECT_LT(model.LogLikelihood(p, scan), best) << "rotation " << rot;
    }
  }
}

TEST(RoadSensorModelTest, RoadAndNonRoadTermsFollowEq35To36) {
  const Roads roads = {{{-100.0, 0.0}, {100.0, 0.0}}};
  const auto field = Field(roads);
  SensorModelParams params;
  params.road_coeff = 1.0;
  params.nonroad_coeff = 0.0;
  RoadSensorModel road_only(field.get(), params);
  std::mt19937_64 rng(1);
  ClassifiedGrid g;
  g.cells = {{{0.0, 4.0}, 1.f}, {{0.0, 25.0}, 0.9f}};  // 4 m and 25 m (clamped to d = 10) off the road
  const PreparedScan s = road_only.Prepare(g, &rng);
  EXPECT_NEAR(road_only.LogLikelihood({0.0, 0.0, 0.0}, s), -(16.0 + 100.0), 1.0);
  params.road_coeff = 0.0;
  params.nonroad_coeff = 1.0;
  RoadSensorModel nonroad_only(field.get(), params);
  g.cells = {{{0.0, 4.0}, 0.1f}, {{0.0, 25.0}, 0.f}};  // (10 − 4)² and (10 − 10)²
  EXPECT_NEAR(nonroad_only.LogLikelihood({0.0, 0.0, 0.0}, nonroad_only.Prepare(g, &rng)), -36.0, 1.5);
  // Subsampling keeps max_cells cells and scales the sum by cells / used.
  params.max_cells = 100;
  RoadSensorModel sub(field.get(), params);
  const ClassifiedGrid big = SimulateGrid(roads, {0.0, 0.0, 0.0});
  const PreparedScan ps = sub.Prepare(big, &rng);
  EXPECT_EQ(ps.road_u.size() + ps.nonroad_u.size(), 100u);
  EXPECT_NEAR(ps.scale, static_cast<double>(big.cells.size()) / 100.0, 1e-12);
}

TEST(ResamplingTest, EffectiveParticles) {
  const std::vector<double> uniform(100, 0.01);
  EXPECT_NEAR(EffectiveParticles(uniform), 100.0, 1e-9);
  std::vector<double> one_hot(100, 0.0);
  one_hot[7] = 1.0;
  EXPECT_NEAR(EffectiveParticles(one_hot), 1.0, 1e-12);
}

TEST(ResamplingTest, StochasticUniversalSamplingKeepsEveryParticleWithWeightAtLeastOneOverN) {
  std::mt19937_64 rng(5);
  for (int trial = 0; trial < 200; ++trial) {
    const size_t n = 10 + static_cast<size_t>(trial % 7) * 37;
    // Heavy-tailed weights: a few large, many tiny.
    std::vector<double> w(n);
    std::exponential_distribution<double> e(1.0);
    double sum = 0.0;
    for (double& v : w) sum += (v = std::pow(e(rng), 4.0));
    for (double& v : w) v /= sum;
    std::uniform_real_distribution<double> u(0.0, 1.0 / static_cast<double>(n));
    const double u0 = trial % 3 == 0 ? 1e-9 / static_cast<double>(n) : u(rng);
    const std::vector<uint32_t> idx = StochasticUniversalSample(w, n, u0);
    ASSERT_EQ(idx.size(), n);
    EXPECT_TRUE(std::is_sorted(idx.begin(), idx.end()));
    std::vector<size_t> count(n, 0);
    for (uint32_t i : idx) ++count[i];
    size_t heavy = 0;
    for (size_t i = 0; i < n; ++i) {
      const double expected = static_cast<double>(n) * w[i];
      // SUS is low-variance: each particle is drawn floor(nw) or ceil(nw) times.
      EXPECT_GE(static_cast<double>(count[i]), std::floor(expected) - 1e-9) << trial << " " << i;
      EXPECT_LE(static_cast<double>(count[i]), std::ceil(expected) + 1e-9) << trial << " " << i;
      if (w[i] >= 1.0 / static_cast<double>(n)) {
        ++heavy;
        EXPECT_GE(count[i], 1u) << "weight " << w[i] << " >= 1/N dropped";
      }
    }
    EXPECT_GT(heavy, 0u);
  }
  // Equal weights: every particle exactly once.
  const std::vector<double> eq(64, 1.0 / 64.0);
  const std::vector<uint32_t> idx = StochasticUniversalSample(eq, 64, 0.5 / 64.0);
  for (uint32_t i = 0; i < 64; ++i) EXPECT_EQ(idx[i], i);
}

TEST(ParticleFilterTest, ErrorsInitAndCircularMean) {
  const Roads roads = {{{-100.0, 0.0}, {100.0, 0.0}}};
  ParticleFilterOptions uniform_start;
  uniform_start.adaptive.init_max_road_distance_m = 0.0;  // the road prior: AdaptiveStartTest
  auto made = ParticleFilter::Create(LocalizerMethod::kRoadClassification, Field(roads), uniform_start);
  ASSERT_TRUE(made.ok());
  ParticleFilter& pf = **made;
  EXPECT_EQ(pf.Predict({1.0, 0.0, 0.0}).code(), StatusCode::kFailedPrecondition);
  EXPECT_EQ(pf.Update({}).code(), StatusCode::kFailedPrecondition);
  EXPECT_EQ(pf.Estimate().status().code(), StatusCode::kFailedPrecondition);
  EXPECT_EQ(ParticleFilter::Create(LocalizerMethod::kDist2Street, nullptr).status().code(),
            StatusCode::kInvalidArgument);
  LocalizerInit bad;
  bad.pose.x_m = std::nan("");
  EXPECT_EQ(pf.Init(bad).code(), StatusCode::kInvalidArgument);

  // Yaw around ±π: the circular mean is π, not 0.
  LocalizerInit init;
  init.pose = {10.0, 2.0, kPi - 0.01};
  init.sigma_xy_m = 0.5;
  init.sigma_yaw_rad = 0.05;
  ASSERT_TRUE(pf.Init(init).ok());
  EXPECT_EQ(pf.size(), 2000u);
  StatusOr<PoseEstimate> e = pf.Estimate();
  ASSERT_TRUE(e.ok());
  EXPECT_NEAR(WrapAngle(e->T_map_base.yaw_rad - (kPi - 0.01)), 0.0, 0.01);
  EXPECT_NEAR(std::sqrt(e->covariance(2, 2)), 0.05, 0.005);
  EXPECT_NEAR(std::sqrt(e->covariance(0, 0)), 0.5, 0.05);
  EXPECT_NEAR(e->T_map_base.x_m, 10.0, 0.05);
  EXPECT_TRUE(e->converged);
  EXPECT_NEAR(e->n_eff, 2000.0, 1e-6);
  EXPECT_EQ(pf.Predict({std::nan(""), 0.0, 0.0}).code(), StatusCode::kInvalidArgument);

  // Global start: 20000 particles uniform in the disc, not converged.
  LocalizerInit global;
  global.mode = InitMode::kGlobal;
  global.pose = {0.0, 0.0, 0.0};
  ASSERT_TRUE(pf.Init(global).ok());
  EXPECT_EQ(pf.size(), 20000u);
  double max_r = 0.0, inner = 0.0;
  for (size_t i = 0; i < pf.size(); ++i) {
    const double r = std::hypot(pf.x_m()[i], pf.y_m()[i]);
    max_r = std::max(max_r, r);
    inner += r < 125.0 ? 1.0 : 0.0;
  }
  EXPECT_LE(max_r, 250.0);
  EXPECT_GT(max_r, 245.0);
  EXPECT_NEAR(inner / 20000.0, 0.25, 0.02);  // area fraction of the inner half-radius disc
  e = pf.Estimate();
  EXPECT_FALSE(e->converged);
  // An empty grid carries no information: weights stay equal, nothing is resampled.
  ASSERT_TRUE(pf.Update(ClassifiedGrid{}).ok());
  EXPECT_EQ(pf.resample_count(), 0u);
}

// A SYNTHETIC drive: irregular blocks (so that the network is not periodic) and a diagonal.
Roads SyntheticCity() {
  Roads roads;
  for (double x : {0.0, 70.0, 160.0, 230.0, 320.0, 400.0}) roads.push_back({{x, -20.0}, {x, 350.0}});
  for (double y : {0.0, 90.0, 160.0, 260.0, 330.0}) roads.push_back({{-20.0, y}, {420.0, y}});
  roads.push_back({{0.0, 90.0}, {160.0, 330.0}});
  return roads;
}

// Ground truth along the roads at 8 m/s, 10 Hz: east on y = 0, north on x = 230, west on y = 260,
// south on x = 70.
std::vector<Pose2d> SyntheticDrive() {
  const std::vector<Eigen::Vector2d> corners = {{10, 0}, {230, 0}, {230, 260}, {70, 260}, {70, 100}};
  std::vector<Pose2d> poses;
  for (size_t k = 1; k < corners.size(); ++k) {
    const Eigen::Vector2d a = corners[k - 1], b = corners[k];
    const double yaw = std::atan2(b.y() - a.y(), b.x() - a.x());
    const int steps = static_cast<int>((b - a).norm() / 0.8);
    for (int i = 0; i < steps; ++i) {
      const Eigen::Vector2d p = a + (b - a) * (static_cast<double>(i) / steps);
      poses.push_back({p.x(), p.y(), yaw});
    }
  }
  return poses;
}

// Mean position error after the first 100 steps when tracking the synthetic drive (global: from
// a disc of `global_radius_m` around the start instead of a rough pose); *final_error the last one.
double TrackSyntheticDrive(LocalizerMethod method, double* dead_reckoning_error, double global_radius_m = 0.0,
                           double* final_error = nullptr) {
  const Roads roads = SyntheticCity();
  auto made = MakeLocalizer(method, Field(roads));
  EXPECT_TRUE(made.ok());
  Localizer& loc = **made;
  const std::vector<Pose2d> truth = SyntheticDrive();
  LocalizerInit init;
  init.pose = {truth[0].x_m + 8.0, truth[0].y_m - 6.0, truth[0].yaw_rad + 0.1};  // rough start
  init.seed = 7;
  if (global_radius_m > 0.0) {
    init.mode = InitMode::kGlobal;
    init.pose = truth[0];
    init.radius_m = global_radius_m;
    init.num_particles = 8000;
  }
  EXPECT_TRUE(loc.Init(init).ok());
  std::mt19937_64 rng(11);
  std::normal_distribution<double> n(0.0, 1.0);
  Pose2d dr = init.pose;
  double sum = 0.0, dr_sum = 0.0;
  int count = 0;
  for (size_t k = 1; k < truth.size(); ++k) {
    const Pose2d& a = truth[k - 1];
    const Pose2d& b = truth[k];
    const double c = std::cos(a.yaw_rad), s = std::sin(a.yaw_rad);
    const double dx = c * (b.x_m - a.x_m) + s * (b.y_m - a.y_m);
    const double dy = -s * (b.x_m - a.x_m) + c * (b.y_m - a.y_m);
    // Noisy odometry with a constant rotational bias of 0.0005 rad per step (0.005 rad/s).
    const OdometryDelta u{dx * (1.0 + 0.02 * n(rng)), dy + 0.01 * n(rng),
                          WrapAngle(b.yaw_rad - a.yaw_rad) + 0.0005 + 0.003 * n(rng)};
    EXPECT_TRUE(loc.Predict(u).ok());
    const double cd = std::cos(dr.yaw_rad), sd = std::sin(dr.yaw_rad);
    dr = {dr.x_m + cd * u.dx_m - sd * u.dy_m, dr.y_m + sd * u.dx_m + cd * u.dy_m, dr.yaw_rad + u.dyaw_rad};
    EXPECT_TRUE(loc.Update(SimulateGrid(roads, b)).ok());
    if (k < 100) continue;
    StatusOr<PoseEstimate> e = loc.Estimate();
    EXPECT_TRUE(e.ok());
    sum += std::hypot(e->T_map_base.x_m - b.x_m, e->T_map_base.y_m - b.y_m);
    if (final_error != nullptr) *final_error = std::hypot(e->T_map_base.x_m - b.x_m, e->T_map_base.y_m - b.y_m);
    dr_sum += std::hypot(dr.x_m - b.x_m, dr.y_m - b.y_m);
    ++count;
  }
  if (dead_reckoning_error != nullptr) *dead_reckoning_error = dr_sum / count;
  return sum / count;
}

TEST(ParticleFilterTest, TracksASyntheticDrive) {
  double dead_reckoning = 0.0;
  const double ours = TrackSyntheticDrive(LocalizerMethod::kRoadClassification, &dead_reckoning);
  EXPECT_LT(ours, 1.5);
  EXPECT_GT(dead_reckoning, 3.0 * ours);  // the filter corrects the biased odometry
  // The baselines run behind the same interface; they see only the travelled roads (Dist2Street
  // cannot fix the position along a road before the first turn), so ours is better.
  const double dist2street = TrackSyntheticDrive(LocalizerMethod::kDist2Street, nullptr);
  const double chamfer = TrackSyntheticDrive(LocalizerMethod::kChamferPath, nullptr);
  EXPECT_LT(dist2street, 30.0);
  EXPECT_LT(chamfer, 50.0);
  EXPECT_LT(ours, dist2street);
  EXPECT_LT(ours, chamfer);
}

TEST(AdaptiveStartTest, KldBoundGrowsWithTheOccupiedBins) {
  // (k − 1)/(2ε) · (1 − 2/(9(k − 1)) + sqrt(2/(9(k − 1))) · z)³ at ε 0.05, z 2.326 (δ 0.01).
  EXPECT_EQ(KldParticleBound(0, 0.05, 2.326), 1u);
  EXPECT_EQ(KldParticleBound(1, 0.05, 2.326), 1u);
  EXPECT_EQ(KldParticleBound(2, 0.05, 2.326), 66u);
  EXPECT_EQ(KldParticleBound(100, 0.05, 2.326), 1347u);
  EXPECT_EQ(KldParticleBound(10000, 0.05, 2.326), 103309u);
  // A tighter bound needs more particles; a belief in more bins needs more.
  EXPECT_GT(KldParticleBound(100, 0.02, 2.326), KldParticleBound(100, 0.05, 2.326));
  for (size_t k = 2; k < 2000; k += 37) EXPECT_LT(KldParticleBound(k, 0.05, 2.326), KldParticleBound(k + 1, 0.05, 2.326));
}

TEST(AdaptiveStartTest, UnconvergedUpdatesKeepToTheCellBudget) {
  AdaptiveStartOptions a;
  a.unconverged_cell_budget = 512000;
  a.min_cells = 32;
  EXPECT_EQ(UnconvergedUpdateCells(2000, 256, a), 256u);   // the tracking size: every allowed cell
  EXPECT_EQ(UnconvergedUpdateCells(8000, 256, a), 64u);
  EXPECT_EQ(UnconvergedUpdateCells(20000, 256, a), 32u);   // never below min_cells
  EXPECT_EQ(UnconvergedUpdateCells(8000, 0, a), 64u);      // max_cells 0 (every cell) is bounded too
  a.unconverged_cell_budget = 0;
  EXPECT_EQ(UnconvergedUpdateCells(20000, 256, a), 256u);  // no budget: max_cells
}

TEST(AdaptiveStartTest, ALargerStartAreaDrawsMoreParticlesUpToTheCap) {
  ParticleFilterOptions o;
  o.global_particles = 20000;
  o.global_radius_m = 250.0;
  o.adaptive.max_global_particles = 50000;
  const double disc = kPi * 250.0 * 250.0;
  EXPECT_EQ(GlobalStartParticles(disc, o), 20000u);
  EXPECT_EQ(GlobalStartParticles(0.1 * disc, o), 20000u);  // a small disc keeps the default
  EXPECT_EQ(GlobalStartParticles(2.0 * disc, o), 40000u);
  EXPECT_EQ(GlobalStartParticles(10.0 * disc, o), 50000u);  // capped
  o.adaptive.max_global_particles = 0;
  EXPECT_EQ(GlobalStartParticles(10.0 * disc, o), 20000u);  // no cap above the default: the default
}

// A global start over the SYNTHETIC city: a 150 m disc around its middle.
LocalizerInit CityDiscStart(size_t particles) {
  LocalizerInit init;
  init.mode = InitMode::kGlobal;
  init.pose = {200.0, 160.0, 0.0};
  init.radius_m = 150.0;
  init.num_particles = particles;
  return init;
}

TEST(AdaptiveStartTest, UnconvergedFiltersWeighEveryNthScan) {
  const Roads roads = SyntheticCity();
  for (size_t every : {size_t{1}, size_t{3}}) {
    ParticleFilterOptions o;
    o.adaptive.unconverged_update_every = every;
    auto pf = ParticleFilter::Create(LocalizerMethod::kRoadClassification, Field(roads), o);
    ASSERT_TRUE(pf.ok());
    const LocalizerInit init = CityDiscStart(3000);
    ASSERT_TRUE((*pf)->Init(init).ok());
    const ClassifiedGrid scan = SimulateGrid(roads, {230.0, 100.0, kPi / 2});
    for (size_t k = 1; k <= every; ++k) {
      ASSERT_TRUE((*pf)->Update(scan).ok());
      const std::vector<double> w = (*pf)->NormalizedWeights();
      const auto [lo, hi] = std::minmax_element(w.begin(), w.end());
      // Equal weights until the every-th scan, which is weighed.
      if (k < every) {
        EXPECT_DOUBLE_EQ(*lo, *hi) << "every " << every << " scan " << k;
      } else {
        EXPECT_LT(*lo, *hi) << "every " << every << " scan " << k;
      }
    }
  }
  ParticleFilterOptions bad;
  bad.adaptive.unconverged_update_every = 0;
  EXPECT_EQ(ParticleFilter::Create(LocalizerMethod::kRoadClassification, Field(roads), bad).status().code(),
            StatusCode::kInvalidArgument);
}

// The global start on the SYNTHETIC city: particles near the roads, most of them along them.
TEST(AdaptiveStartTest, GlobalStartDrawsNearRoadsAndAlongThem) {
  const Roads roads = SyntheticCity();
  ParticleFilterOptions o;
  o.adaptive.init_max_road_distance_m = 6.0;
  o.adaptive.road_aligned_fraction = 0.8;
  o.adaptive.road_yaw_sigma_rad = 0.05;
  auto pf = ParticleFilter::Create(LocalizerMethod::kRoadClassification, Field(roads), o);
  ASSERT_TRUE(pf.ok());
  LocalizerInit init = CityDiscStart(5000);
  ASSERT_TRUE((*pf)->Init(init).ok());
  ASSERT_EQ((*pf)->size(), 5000u);
  size_t aligned = 0;
  for (size_t i = 0; i < (*pf)->size(); ++i) {
    const Eigen::Vector2d p((*pf)->x_m()[i], (*pf)->y_m()[i]);
    ASSERT_LE((p - Eigen::Vector2d(200.0, 160.0)).norm(), 150.0 + 1e-9);
    ASSERT_LE(DistanceToPolylinesM(p, roads), 6.0 + 0.75) << p.transpose();  // one cell of raster error
    // The roads run east-west, north-south or along the diagonal (atan2(240, 160)).
    double best = kPi;
    for (double heading : {0.0, kPi / 2, std::atan2(240.0, 160.0)}) {
      best = std::min(best, std::abs(std::remainder((*pf)->yaw_rad()[i] - heading, kPi)));
    }
    if (best < 0.2) ++aligned;
  }
  // 80 % aligned plus the share of the uniform 20 % that falls within ±0.2 rad of a road by chance
  // (3 · 0.4 / π of them): about 0.8 + 0.2 · 0.38 = 0.88.
  EXPECT_GT(static_cast<double>(aligned) / 5000.0, 0.84);
  EXPECT_LT(static_cast<double>(aligned) / 5000.0, 0.92);

  // In a box instead of the disc, and with the road prior off: anywhere in the box.
  o.adaptive.init_max_road_distance_m = 0.0;
  auto uniform = ParticleFilter::Create(LocalizerMethod::kRoadClassification, Field(roads), o);
  ASSERT_TRUE(uniform.ok());
  init.area_map = {-20.0, -20.0, 420.0, 350.0};
  ASSERT_TRUE((*uniform)->Init(init).ok());
  size_t far_from_roads = 0;
  for (size_t i = 0; i < (*uniform)->size(); ++i) {
    const Eigen::Vector2d p((*uniform)->x_m()[i], (*uniform)->y_m()[i]);
    ASSERT_TRUE(p.x() >= -20.0 && p.x() <= 420.0 && p.y() >= -20.0 && p.y() <= 350.0) << p.transpose();
    if (DistanceToPolylinesM(p, roads) > 10.0) ++far_from_roads;
  }
  EXPECT_GT(far_from_roads, 1000u);
  init.area_map = {0.0, 0.0, std::nan(""), 1.0};
  EXPECT_EQ((*uniform)->Init(init).code(), StatusCode::kInvalidArgument);
}

TEST(AdaptiveStartTest, KldSamplingShrinksTheParticlesAsTheBeliefConcentrates) {
  // The synthetic drive from a 100 m disc with 8000 particles: with KLD-sampling the resamplings
  // of the unconverged filter draw fewer particles as the hypotheses die out; without, all 8000.
  size_t least_with = 1u << 30, least_without = 1u << 30;
  for (bool kld : {true, false}) {
    const Roads roads = SyntheticCity();
    ParticleFilterOptions o;
    o.adaptive.kld_sampling = kld;
    o.global_particles = 8000;
    o.tracking_particles = 500;
    o.shrink_when_converged = false;
    auto pf = ParticleFilter::Create(LocalizerMethod::kRoadClassification, Field(roads), o);
    ASSERT_TRUE(pf.ok());
    const std::vector<Pose2d> truth = SyntheticDrive();
    LocalizerInit init;
    init.mode = InitMode::kGlobal;
    init.pose = truth[0];
    init.radius_m = 100.0;
    init.seed = 7;
    ASSERT_TRUE((*pf)->Init(init).ok());
    ASSERT_EQ((*pf)->size(), 8000u);
    size_t& least = kld ? least_with : least_without;
    for (size_t k = 1; k < truth.size() && !(*pf)->converged(); ++k) {
      const Pose2d& a = truth[k - 1];
      const Pose2d& b = truth[k];
      const double c = std::cos(a.yaw_rad), s = std::sin(a.yaw_rad);
      ASSERT_TRUE((*pf)->Predict({c * (b.x_m - a.x_m) + s * (b.y_m - a.y_m), -s * (b.x_m - a.x_m) + c * (b.y_m - a.y_m),
                                  WrapAngle(b.yaw_rad - a.yaw_rad)}).ok());
      ASSERT_TRUE((*pf)->Update(SimulateGrid(roads, b)).ok());
      least = std::min(least, (*pf)->size());
      ASSERT_GE((*pf)->size(), 500u);
      ASSERT_LE((*pf)->size(), 8000u);
    }
    EXPECT_TRUE((*pf)->converged()) << "kld " << kld;
  }
  EXPECT_EQ(least_without, 8000u);
  EXPECT_LT(least_with, 4000u);
}

TEST(ParticleFilterTest, GlobalStartConvergesOnASyntheticDrive) {
  // 8000 particles uniform within 100 m and any yaw; the tempered scan likelihood keeps the
  // hypotheses alive until the drive's turns and the diagonal single out the true one.
  double final_error = 1e9;
  TrackSyntheticDrive(LocalizerMethod::kRoadClassification, nullptr, 100.0, &final_error);
  EXPECT_LT(final_error, 3.0);
}

}  // namespace
}  // namespace mapserver::localization
