// Sweep motion compensation (server/core/registration/deskew.h) on a SYNTHETIC sweep: a ring of
// walls seen by a sensor that moves and turns while its sweep turns counter-clockwise.
#include <gtest/gtest.h>

#include <cmath>
#include <vector>

#include "server/core/registration/deskew.h"

namespace mapserver::registration {
namespace {

Transform3d Motion(double forward_m, double left_m, double yaw_deg) {
  Transform3d T = Transform3d::Identity();
  T.linear() = Eigen::AngleAxisd(yaw_deg * M_PI / 180, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  T.translation() = Eigen::Vector3d(forward_m, left_m, 0.0);
  return T;
}

TEST(DeskewTest, SweepFractionRunsCounterClockwiseFromBehind) {
  EXPECT_NEAR(SweepFraction(10, 0), 0.0, 1e-12);     // ahead: the scan's time
  EXPECT_NEAR(SweepFraction(0, 10), 0.25, 1e-12);    // left: a quarter period later
  EXPECT_NEAR(SweepFraction(0, -10), -0.25, 1e-12);  // right: a quarter earlier
  EXPECT_NEAR(SweepFraction(-10, 1e-9), 0.5, 1e-6);  // just left of behind: the end
  EXPECT_NEAR(SweepFraction(-10, -1e-9), -0.5, 1e-6);
}

TEST(DeskewTest, ScaledMotionInterpolatesAndRunsBackwards) {
  const Transform3d m = Motion(1.0, 0.2, 4.0);
  const Transform3d half = ScaledMotion(m, 0.5);
  EXPECT_TRUE((half * half).isApprox(Transform3d(Motion(1.0, 0.2, 4.0)), 1e-2));
  EXPECT_NEAR(YawRad(half), 2.0 * M_PI / 180, 1e-12);
  const Transform3d back = ScaledMotion(m, -0.5);
  EXPECT_NEAR(YawRad(back), -2.0 * M_PI / 180, 1e-12);
  EXPECT_TRUE(back.translation().isApprox(-half.translation(), 1e-12));
  EXPECT_TRUE(ScaledMotion(m, 0.0).isApprox(Transform3d::Identity(), 1e-12));
}

TEST(DeskewTest, CompensatedSweepMatchesTheSceneAtTheScanTime) {
  // SYNTHETIC: walls on a circle of 30 m; the sensor moves 1 m and turns 1.5 deg per period.
  const Transform3d motion = Motion(1.0, 0.05, 1.5);
  std::vector<Eigen::Vector3d> scene;
  for (int i = 0; i < 3600; ++i) {
    const double a = i * 2 * M_PI / 3600;
    scene.emplace_back(30 * std::cos(a), 30 * std::sin(a), 0.5 * std::sin(5 * a));
  }
  // Each point as the sensor saw it at its time s within the sweep: in the frame of the pose
  // at s. The azimuth (and so s) is solved by iterating, as the pose depends on it.
  std::vector<PointXYZI> swept;
  double raw_error = 0.0;
  for (const Eigen::Vector3d& p : scene) {
    double s = SweepFraction(p.x(), p.y());
    Eigen::Vector3d seen = p;
    for (int k = 0; k < 20; ++k) {
      seen = ScaledMotion(motion, s).inverse() * p;
      s = SweepFraction(seen.x(), seen.y());
    }
    raw_error = std::max(raw_error, (seen - p).norm());
    swept.push_back({static_cast<float>(seen.x()), static_cast<float>(seen.y()), static_cast<float>(seen.z()), 0.f});
  }
  const std::vector<PointXYZI> compensated = Deskew(swept, motion);
  ASSERT_EQ(compensated.size(), scene.size());
  double error = 0.0;
  for (size_t i = 0; i < scene.size(); ++i) {
    error = std::max(error, (Eigen::Vector3d(compensated[i].x, compensated[i].y, compensated[i].z) - scene[i]).norm());
  }
  EXPECT_GT(raw_error, 0.4);  // uncompensated, the sweep is bent by decimetres
  EXPECT_LT(error, 0.01);
}

}  // namespace
}  // namespace mapserver::registration
