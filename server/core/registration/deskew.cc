#include "server/core/registration/deskew.h"

#include <Eigen/Geometry>

#include <algorithm>
#include <cmath>
#include <numbers>

namespace mapserver::registration {

double SweepFraction(double x, double y) {
  // Counter-clockwise: the azimuth grows as time goes on; ahead (azimuth 0) is the scan's time.
  return std::atan2(y, x) / (2.0 * std::numbers::pi);
}

Transform3d ScaledMotion(const Transform3d& motion, double factor) {
  const Eigen::Quaterniond q(motion.linear());
  const Eigen::Quaterniond identity = Eigen::Quaterniond::Identity();
  Transform3d out = Transform3d::Identity();
  out.linear() = (factor >= 0.0 ? identity.slerp(factor, q) : identity.slerp(-factor, q.conjugate())).toRotationMatrix();
  out.translation() = factor * motion.translation();
  return out;
}

std::vector<PointXYZI> Deskew(const std::vector<PointXYZI>& points_sensor, const Transform3d& motion_per_period) {
  // The poses at kSteps times over the sweep (a point's pose is its nearest: within 1/1438 of a
  // period, 0.5 mm at 7 m/s).
  constexpr int kSteps = 720;
  std::vector<Transform3d> poses;
  poses.reserve(kSteps);
  for (int i = 0; i < kSteps; ++i) poses.push_back(ScaledMotion(motion_per_period, -0.5 + i / (kSteps - 1.0)));
  std::vector<PointXYZI> out = points_sensor;
  for (PointXYZI& p : out) {
    const double s = SweepFraction(p.x, p.y);
    const int i = std::clamp(static_cast<int>(std::lround((s + 0.5) * (kSteps - 1))), 0, kSteps - 1);
    const Eigen::Vector3d v = poses[static_cast<size_t>(i)] * Eigen::Vector3d(p.x, p.y, p.z);
    p.x = static_cast<float>(v.x());
    p.y = static_cast<float>(v.y());
    p.z = static_cast<float>(v.z());
  }
  return out;
}

}  // namespace mapserver::registration
