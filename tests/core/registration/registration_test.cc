// Scan registration (server/core/registration) on SYNTHETIC scenes with known transforms: the
// voxel map's neighbour queries, ICP's recovery of a known offset (also with outliers), its
// covariance along a corridor (large along it, small across), its refusal far off the map, and
// LiDAR odometry on a synthetic drive.
#include <gtest/gtest.h>

#include <cmath>
#include <random>
#include <vector>

#include "server/core/registration/icp.h"
#include "server/core/registration/lidar_odometry.h"
#include "server/core/registration/voxel_point_map.h"

namespace mapserver::registration {
namespace {

// A street: ground and two house fronts along x, 8 m either side; with `features`, the fronts
// step back 1 m every other 5 m (with the side walls of the steps), a few boxes (parked cars)
// and poles. Sampled every `step_m`.
std::vector<Eigen::Vector3d> SyntheticStreet(double step_m, bool features = true) {
  std::vector<Eigen::Vector3d> points;
  const auto front_y = [features](double x) { return features && static_cast<int>(std::floor(x / 5.0)) % 2 != 0 ? 9.0 : 8.0; };
  for (double x = -40; x <= 40; x += step_m) {
    for (double y = -8; y <= 8; y += step_m) points.emplace_back(x, y, -1.7);
    for (double z = -1.7; z <= 4; z += step_m) {
      points.emplace_back(x, front_y(x), z);
      points.emplace_back(x, -front_y(x + 2.5), z);
    }
  }
  if (!features) return points;
  for (double x = -40; x <= 40; x += 5.0) {  // the side walls of the steps
    for (double d = 0; d <= 1.0; d += step_m) {
      for (double z = -1.7; z <= 4; z += step_m) {
        points.emplace_back(x, 8.0 + d, z);
        points.emplace_back(x - 2.5, -8.0 - d, z);
      }
    }
  }
  for (double cx : {-25.0, -9.0, 6.0, 21.0}) {
    const double cy = cx > 0 ? 5.5 : -5.0;
    for (double x = cx - 2.2; x <= cx + 2.2; x += step_m) {
      for (double z = -1.7; z <= -0.2; z += step_m) {
        points.emplace_back(x, cy - 0.9, z);
        points.emplace_back(x, cy + 0.9, z);
      }
    }
    for (double y = cy - 0.9; y <= cy + 0.9; y += step_m) {
      for (double z = -1.7; z <= -0.2; z += step_m) {
        points.emplace_back(cx - 2.2, y, z);
        points.emplace_back(cx + 2.2, y, z);
      }
    }
  }
  for (double x : {-30.0, -12.5, 3.0, 17.0, 33.0}) {  // poles
    for (double z = -1.7; z <= 3.0; z += step_m) {
      for (int a = 0; a < 8; ++a) {
        points.emplace_back(x + 0.15 * std::cos(a * 0.785), 7.0 + 0.15 * std::sin(a * 0.785), z);
      }
    }
  }
  return points;
}

Transform3d Pose(double x, double y, double z, double yaw_deg, double pitch_deg = 0, double roll_deg = 0) {
  Transform3d T = Transform3d::Identity();
  T.linear() = (Eigen::AngleAxisd(yaw_deg * M_PI / 180, Eigen::Vector3d::UnitZ()) *
                Eigen::AngleAxisd(pitch_deg * M_PI / 180, Eigen::Vector3d::UnitY()) *
                Eigen::AngleAxisd(roll_deg * M_PI / 180, Eigen::Vector3d::UnitX()))
                   .toRotationMatrix();
  T.translation() = Eigen::Vector3d(x, y, z);
  return T;
}

std::vector<Eigen::Vector3d> Transformed(const Transform3d& T, const std::vector<Eigen::Vector3d>& points) {
  std::vector<Eigen::Vector3d> out;
  for (const Eigen::Vector3d& p : points) out.push_back(T * p);
  return out;
}

double TranslationError(const Transform3d& a, const Transform3d& b) {
  return (a.inverse() * b).translation().norm();
}

double RotationErrorRad(const Transform3d& a, const Transform3d& b) {
  return Eigen::AngleAxisd((a.inverse() * b).linear()).angle();
}

TEST(VoxelPointMapTest, NearestNeighboursAreSortedBoundedAndCapped) {
  VoxelPointMap map(1.0, 3);  // points at least 1 / sqrt(3) = 0.58 m apart in a voxel
  map.Add({{0.05, 0.05, 0.05}, {0.2, 0.05, 0.05}, {0.7, 0.05, 0.05}, {0.05, 0.7, 0.05}, {0.7, 0.7, 0.05},
           {1.5, 0.1, 0.1}, {5, 5, 5}});
  // (0.2, ..) is too close to the first point; (0.7, 0.7, ..) is the voxel's fourth.
  EXPECT_EQ(map.num_points(), 5u);
  std::vector<Eigen::Vector3d> out;
  ASSERT_EQ(map.Nearest({1.0, 0.1, 0.1}, 2.0, 2, &out), 2);
  EXPECT_TRUE(out[0].isApprox(Eigen::Vector3d(0.7, 0.05, 0.05)));
  EXPECT_TRUE(out[1].isApprox(Eigen::Vector3d(1.5, 0.1, 0.1)));
  EXPECT_EQ(map.Nearest({1.0, 0.1, 0.1}, 0.25, 5, &out), 0);
  EXPECT_EQ(map.Nearest({5.2, 5.2, 5.2}, 1.0, 5, &out), 1);
  map.RemoveFartherThan(Eigen::Vector3d::Zero(), 3.0);
  EXPECT_EQ(map.num_points(), 4u);
  EXPECT_EQ(VoxelDownsample({{0.1, 0, 0}, {0.2, 0, 0}, {1.1, 0, 0}}, 1.0).size(), 2u);
}

TEST(IcpTest, RecoversAKnownOffset) {
  VoxelPointMap map(1.0, 20);
  map.Add(SyntheticStreet(0.1));
  const Transform3d truth = Pose(0.4, -0.3, 0.05, 3.0, 0.5, -0.4);
  // The source: the scene seen from `truth` (coarser sampling, so no point coincides).
  const std::vector<Eigen::Vector3d> source =
      VoxelDownsample(Transformed(truth.inverse(), SyntheticStreet(0.13)), 0.5);
  auto result = RegisterCoarseToFine(source, map, Transform3d::Identity(), {2.0, 1.0, 0.5}, IcpOptions{});
  ASSERT_TRUE(result.ok()) << result.status().ToString();
  EXPECT_LT(TranslationError(result->T_target_source, truth), 0.01);
  EXPECT_LT(RotationErrorRad(result->T_target_source, truth), 0.001);
  EXPECT_TRUE(result->converged);
  EXPECT_GT(result->plane_correspondences, result->correspondences / 2);
}

TEST(IcpTest, OutliersDoNotPullTheResult) {
  VoxelPointMap map(1.0, 20);
  map.Add(SyntheticStreet(0.1));
  const Transform3d truth = Pose(-0.25, 0.2, 0.0, -2.0);
  std::vector<Eigen::Vector3d> source = VoxelDownsample(Transformed(truth.inverse(), SyntheticStreet(0.13)), 0.5);
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> x(-40, 40), y(-7.5, 7.5), z(-1.5, 3.5);
  const size_t clean = source.size();
  for (size_t i = 0; i < clean / 4; ++i) source.emplace_back(x(rng), y(rng), z(rng));  // 20 % clutter
  auto result = RegisterCoarseToFine(source, map, Transform3d::Identity(), {2.0, 1.0, 0.5}, IcpOptions{});
  ASSERT_TRUE(result.ok()) << result.status().ToString();
  EXPECT_LT(TranslationError(result->T_target_source, truth), 0.02);
  EXPECT_LT(RotationErrorRad(result->T_target_source, truth), 0.002);
}

TEST(IcpTest, ACorridorIsUncertainAlongItself) {
  VoxelPointMap map(1.0, 20);
  map.Add(SyntheticStreet(0.1, /*features=*/false));  // ground and two plain walls along x
  // The sensor sees the middle 30 m of the 80 m corridor.
  std::vector<Eigen::Vector3d> source;
  for (const Eigen::Vector3d& p : VoxelDownsample(SyntheticStreet(0.13, false), 0.5)) {
    if (std::abs(p.x()) < 15.0) source.push_back(p);
  }
  auto result = Register(source, map, Pose(0.0, 0.1, 0.0, 0.5), IcpOptions{});
  ASSERT_TRUE(result.ok()) << result.status().ToString();
  const auto& cov = result->covariance;
  EXPECT_GT(cov(0, 0), 10.0 * cov(1, 1)) << cov;  // x (along) against y (across)
  EXPECT_GT(cov(0, 0), 10.0 * cov(2, 2)) << cov;
  EXPECT_NEAR(result->T_target_source.translation().y(), 0.0, 0.01);
}

TEST(IcpTest, FarOffTheMapIsAFailedPrecondition) {
  VoxelPointMap map(1.0, 20);
  map.Add(SyntheticStreet(0.1));
  const std::vector<Eigen::Vector3d> source = VoxelDownsample(SyntheticStreet(0.13), 0.5);
  auto result = Register(source, map, Pose(0, 0, 50, 0), IcpOptions{});
  ASSERT_FALSE(result.ok());
  EXPECT_EQ(result.status().code(), StatusCode::kFailedPrecondition);
}

// A rotation that drifted from orthonormal comes back; left as it was, each chained
// `inverse() * T` (a transpose) roughly triples the drift, and LiDAR odometry diverged after
// about 35 real scans.
TEST(IcpTest, OrthonormalizedRestoresARotation) {
  Transform3d T = Pose(1, 2, 3, 20, 5, -3);
  T.linear() *= 1.001;
  const Transform3d fixed = Orthonormalized(T);
  EXPECT_LT((fixed.linear().transpose() * fixed.linear() - Eigen::Matrix3d::Identity()).norm(), 1e-12);
  EXPECT_LT(RotationErrorRad(fixed, Pose(1, 2, 3, 20, 5, -3)), 1e-9);
  EXPECT_TRUE(fixed.translation().isApprox(Eigen::Vector3d(1, 2, 3)));
}

TEST(LidarOdometryTest, FollowsASyntheticDrive) {
  // Scans of the street from a sensor driving along x at 1 m per scan, turning slightly.
  const std::vector<Eigen::Vector3d> scene = SyntheticStreet(0.1);
  LidarOdometryOptions options;
  options.max_range_m = 30.0;
  LidarOdometry odometry(options);
  Transform3d T_world_sensor0 = Pose(-20, -1, 0, 0);
  Transform3d T_world_sensor = T_world_sensor0;
  double max_error_m = 0.0;
  for (int k = 0; k < 20; ++k) {
    std::vector<PointXYZI> scan;
    const Transform3d T_sensor_world = T_world_sensor.inverse();
    for (size_t i = static_cast<size_t>(k) % 3; i < scene.size(); i += 3) {
      const Eigen::Vector3d p = T_sensor_world * scene[i];
      if (p.norm() < 30.0) scan.push_back({static_cast<float>(p.x()), static_cast<float>(p.y()), static_cast<float>(p.z()), 0.f});
    }
    auto step = odometry.Add(scan);
    ASSERT_TRUE(step.ok()) << k << ": " << step.status().ToString();
    EXPECT_EQ(step->registered, k > 0);
    const Transform3d truth = T_world_sensor0.inverse() * T_world_sensor;
    max_error_m = std::max(max_error_m, TranslationError(step->T_odom_sensor, truth));
    T_world_sensor = T_world_sensor * Pose(1.0, 0.02, 0, 0.3);
  }
  EXPECT_LT(max_error_m, 0.05);
}

}  // namespace
}  // namespace mapserver::registration
