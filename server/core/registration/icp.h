// Scan registration by ICP against a VoxelPointMap (issue 20): point-to-plane where the target's
// neighbours form a plane, point-to-point elsewhere, with the Geman-McClure robust kernel, solved
// by Gauss-Newton on SE(3) (right perturbation T exp(xi), about the source frame's origin),
// coarse to fine over correspondence distances.
//
// Residuals for a source point p (in the source frame) moved to p' = T p, with its target
// neighbours q_1..q_k (nearest first):
// - none where the neighbours lie along a line (middle eigenvalue of their covariance below
//   max_planarity times the largest: a ring of the sensor on the ground, an edge);
// - plane (k >= plane_neighbors and the smallest eigenvalue below max_planarity times the
//   middle one): r = n · (p' - mean(q)), J = [m^T, (p x m)^T] with m = R^T n;
// - else point (when point_fallback): r = p' - q_1, J = [R, -R [p]x].
// The neighbours come from within max(max_correspondence_m, the map's voxel); a residual beyond
// max_correspondence_m is no correspondence.
// Weight w = kappa^2 / (kappa + r^2)^2 with kappa = kernel_scale_m^2 (Geman-McClure).
// Covariance of the result (translation along the source frame's x, y, z, then rotation about
// them): sigma^2 (J^T W J)^-1, sigma^2 = sum(w r^2) / (rows - 6).
// Thread-safety: free functions on const inputs.
#pragma once

#include <Eigen/Core>

#include <vector>

#include "common/pose.h"
#include "common/status.h"
#include "server/core/registration/voxel_point_map.h"

namespace mapserver::registration {

struct IcpOptions {
  int max_iterations = 50;
  double max_correspondence_m = 1.0;  // farther neighbours are no correspondence
  double kernel_scale_m = 0.0;        // 0: a third of max_correspondence_m
  int plane_neighbors = 5;            // neighbours a plane is fitted to (<= 16)
  double max_planarity = 0.2;         // smallest / middle eigenvalue below which it is a plane
  bool point_to_plane = true;         // false: point-to-point only
  // With point_to_plane: correspondences whose neighbours form no plane give point-to-point
  // residuals (true) or none (false).
  bool point_fallback = true;
  double converged_translation_m = 1e-4;  // an update smaller than both ends the iterations
  double converged_rotation_rad = 1e-5;
  size_t min_correspondences = 30;
};

struct IcpResult {
  Transform3d T_target_source = Transform3d::Identity();
  bool converged = false;   // the last update was below the thresholds within max_iterations
  int iterations = 0;
  size_t correspondences = 0;  // of the last iteration
  size_t plane_correspondences = 0;
  double rmse_m = 0.0;  // root mean square residual of the last iteration (unweighted)
  Eigen::Matrix<double, 6, 6> covariance = Eigen::Matrix<double, 6, 6>::Identity();
};

// Registers `source_points` (source frame) to `target` from `initial` (T_target_source).
// Errors: FAILED_PRECONDITION when an iteration finds fewer than min_correspondences
// correspondences (the scan is not over the map, or the initial guess is far off).
StatusOr<IcpResult> Register(const std::vector<Eigen::Vector3d>& source_points, const VoxelPointMap& target,
                             const Transform3d& initial, const IcpOptions& options);

// Register() once per correspondence distance of `stages_m` (coarse to fine), each from the
// result of the one before; the kernel scales with the stage. The result is the last stage's.
StatusOr<IcpResult> RegisterCoarseToFine(const std::vector<Eigen::Vector3d>& source_points,
                                         const VoxelPointMap& target, const Transform3d& initial,
                                         const std::vector<double>& stages_m, IcpOptions options);

// `T` with its rotation made orthonormal again (products of rotations drift from it, and
// Isometry3d::inverse() transposes, which amplifies the drift in every chained product).
Transform3d Orthonormalized(const Transform3d& T);

// exp of a twist (translation v, rotation w) as a rigid transform.
Transform3d ExpSe3(const Eigen::Matrix<double, 6, 1>& xi);

}  // namespace mapserver::registration
