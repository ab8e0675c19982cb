// Rigid transforms between named frames, on Eigen.
//
// Naming: `T_a_b` maps coordinates expressed in frame b into frame a, so
// `p_map = T_map_sensor * p_sensor` and `T_map_sensor = T_map_base * T_base_sensor`.
// Frames used across the project: `map` (local ENU at the map's geodetic origin), `odom`,
// `base` (robot body), `sensor` (the LiDAR), `imu`, `cam0` / `rect` (KITTI cameras).
#pragma once

#include <Eigen/Geometry>
#include <array>
#include <cmath>

namespace mapserver {

using Transform3d = Eigen::Isometry3d;

// A transform from the 12 numbers of a row-major 3x4 matrix [R|t] (KITTI text files).
// The rotation part is used as given (not re-orthonormalised).
inline Transform3d TransformFromRowMajor3x4(const std::array<double, 12>& v) {
  Transform3d T = Transform3d::Identity();
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 4; ++c) T.matrix()(r, c) = v[static_cast<size_t>(r * 4 + c)];
  }
  return T;
}

// Yaw (rotation about z) of a transform [rad], in (-pi, pi].
inline double YawRad(const Transform3d& T) {
  return std::atan2(T.linear()(1, 0), T.linear()(0, 0));
}

// The angle between the yaws of two transforms [deg], in [0, 180].
inline double YawDifferenceDeg(const Transform3d& a, const Transform3d& b) {
  constexpr double kPi = 3.14159265358979323846;
  return std::abs(std::remainder(YawRad(a) - YawRad(b), 2.0 * kPi)) * 180.0 / kPi;
}

}  // namespace mapserver
