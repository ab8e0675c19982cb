#include "server/core/registration/icp.h"

#include <Eigen/Cholesky>
#include <Eigen/Eigenvalues>
#include <Eigen/SVD>
#include <Eigen/Geometry>

#include <algorithm>
#include <cmath>
#include <string>

namespace mapserver::registration {
namespace {

using Vector6d = Eigen::Matrix<double, 6, 1>;
using Matrix6d = Eigen::Matrix<double, 6, 6>;

Eigen::Matrix3d Skew(const Eigen::Vector3d& v) {
  Eigen::Matrix3d m;
  m << 0, -v.z(), v.y(), v.z(), 0, -v.x(), -v.y(), v.x(), 0;
  return m;
}

// The normal equations of one iteration.
struct Normal {
  Matrix6d JtJ = Matrix6d::Zero();
  Vector6d Jtr = Vector6d::Zero();
  double weighted_sq = 0.0;
  double sq = 0.0;
  size_t rows = 0;
  size_t correspondences = 0;
  size_t planes = 0;
  size_t lines = 0;
};

Normal Linearize(const std::vector<Eigen::Vector3d>& source, const VoxelPointMap& target, const Transform3d& T,
                 const IcpOptions& o, double kappa) {
  Normal n;
  std::vector<Eigen::Vector3d> neighbours;
  const Eigen::Matrix3d R = T.linear();
  const Eigen::Matrix3d R_transpose = R.transpose();
  const int k = o.point_to_plane ? std::clamp(o.plane_neighbors, 1, 16) : 1;
  for (const Eigen::Vector3d& p_source : source) {
    const Eigen::Vector3d p = T * p_source;
    // Plane neighbours come from around the point whatever the gate; the gate is on the residual.
    const int found = target.Nearest(p, std::max(o.max_correspondence_m, target.voxel_size_m()), k, &neighbours);
    if (found == 0) continue;
    const double nearest_sq = (neighbours[0] - p).squaredNorm();
    bool plane = false, line = false;
    Eigen::Vector3d normal = Eigen::Vector3d::Zero(), on_plane = Eigen::Vector3d::Zero();
    if (o.point_to_plane && found >= std::max(3, o.plane_neighbors)) {
      Eigen::Vector3d mean = Eigen::Vector3d::Zero();
      for (int i = 0; i < found; ++i) mean += neighbours[static_cast<size_t>(i)];
      mean /= static_cast<double>(found);
      Eigen::Matrix3d cov = Eigen::Matrix3d::Zero();
      for (int i = 0; i < found; ++i) {
        const Eigen::Vector3d d = neighbours[static_cast<size_t>(i)] - mean;
        cov += d * d.transpose();
      }
      Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> eig;
      eig.computeDirect(cov);
      const Eigen::Vector3d values = eig.eigenvalues();  // ascending
      if (values(1) < o.max_planarity * values(2)) {
        // Neighbours along a line (a ring of the sensor on the ground, an edge): the line
        // constrains the point only across it, and a ring moves with the sensor; no residual.
        line = true;
      } else if (values(0) < o.max_planarity * values(1)) {
        plane = true;
        normal = eig.eigenvectors().col(0);
        on_plane = mean;
      }
    }
    if (line) {
      ++n.lines;
      continue;
    }
    if (plane && std::abs(normal.dot(p - on_plane)) > o.max_correspondence_m) plane = false;
    if (!plane && nearest_sq > o.max_correspondence_m * o.max_correspondence_m) continue;
    if (plane) {
      const double r = normal.dot(p - on_plane);
      // Right perturbation T exp(xi): about the source frame's origin (the sensor), so that
      // rotation and translation stay apart however far the sensor is from the target's origin.
      const Eigen::Vector3d n_source = R_transpose * normal;
      Eigen::Matrix<double, 1, 6> J;
      J << n_source.transpose(), p_source.cross(n_source).transpose();
      const double w = kappa * kappa / ((kappa + r * r) * (kappa + r * r));
      n.JtJ += w * J.transpose() * J;
      n.Jtr += w * J.transpose() * r;
      n.weighted_sq += w * r * r;
      n.sq += r * r;
      n.rows += 1;
      ++n.planes;
      ++n.correspondences;
    } else if (!o.point_to_plane || o.point_fallback) {
      const Eigen::Vector3d r = p - neighbours[0];
      Eigen::Matrix<double, 3, 6> J;
      J << R, -R * Skew(p_source);
      const double r_sq = r.squaredNorm();
      const double w = kappa * kappa / ((kappa + r_sq) * (kappa + r_sq));
      n.JtJ += w * J.transpose() * J;
      n.Jtr += w * J.transpose() * r;
      n.weighted_sq += w * r_sq;
      n.sq += r_sq;
      n.rows += 3;
      ++n.correspondences;
    }
  }
  return n;
}

}  // namespace

Transform3d Orthonormalized(const Transform3d& T) {
  Transform3d out = T;
  // The nearest rotation (polar decomposition): U V^T of the SVD.
  const Eigen::JacobiSVD<Eigen::Matrix3d> svd(T.linear(), Eigen::ComputeFullU | Eigen::ComputeFullV);
  Eigen::Matrix3d R = svd.matrixU() * svd.matrixV().transpose();
  if (R.determinant() < 0.0) {
    Eigen::Matrix3d U = svd.matrixU();
    U.col(2) *= -1.0;
    R = U * svd.matrixV().transpose();
  }
  out.linear() = R;
  return out;
}

Transform3d ExpSe3(const Vector6d& xi) {
  const Eigen::Vector3d v = xi.head<3>(), w = xi.tail<3>();
  const double theta = w.norm();
  Transform3d T = Transform3d::Identity();
  if (theta < 1e-12) {
    T.translation() = v;
    return T;
  }
  const Eigen::Matrix3d W = Skew(w);
  const Eigen::Matrix3d R = Eigen::AngleAxisd(theta, w / theta).toRotationMatrix();
  const Eigen::Matrix3d V = Eigen::Matrix3d::Identity() + (1.0 - std::cos(theta)) / (theta * theta) * W +
                            (theta - std::sin(theta)) / (theta * theta * theta) * W * W;
  T.linear() = R;
  T.translation() = V * v;
  return T;
}

StatusOr<IcpResult> Register(const std::vector<Eigen::Vector3d>& source_points, const VoxelPointMap& target,
                             const Transform3d& initial, const IcpOptions& o) {
  const double scale = o.kernel_scale_m > 0.0 ? o.kernel_scale_m : o.max_correspondence_m / 3.0;
  const double kappa = scale * scale;
  IcpResult result;
  result.T_target_source = Orthonormalized(initial);
  Normal last;
  for (int iteration = 0; iteration < o.max_iterations; ++iteration) {
    last = Linearize(source_points, target, result.T_target_source, o, kappa);
    result.iterations = iteration + 1;
    if (last.correspondences < o.min_correspondences) {
      return FailedPreconditionError("registration: " + std::to_string(last.correspondences) +
                                     " correspondences within " + std::to_string(o.max_correspondence_m) +
                                     " m (need " + std::to_string(o.min_correspondences) + ")");
    }
    const Vector6d dx = last.JtJ.ldlt().solve(-last.Jtr);
    if (!dx.allFinite()) return FailedPreconditionError("registration: degenerate normal equations");
    result.T_target_source = Orthonormalized(result.T_target_source * ExpSe3(dx));
    if (dx.head<3>().norm() < o.converged_translation_m && dx.tail<3>().norm() < o.converged_rotation_rad) {
      result.converged = true;
      break;
    }
  }
  result.correspondences = last.correspondences;
  result.plane_correspondences = last.planes;
  result.rmse_m = last.correspondences > 0 ? std::sqrt(last.sq / static_cast<double>(last.correspondences)) : 0.0;
  const double dof = static_cast<double>(last.rows) - 6.0;
  const double sigma_sq = dof > 0.0 ? last.weighted_sq / dof : 1.0;
  result.covariance = sigma_sq * last.JtJ.inverse();
  return result;
}

StatusOr<IcpResult> RegisterCoarseToFine(const std::vector<Eigen::Vector3d>& source_points,
                                         const VoxelPointMap& target, const Transform3d& initial,
                                         const std::vector<double>& stages_m, IcpOptions options) {
  Transform3d T = initial;
  StatusOr<IcpResult> result = InvalidArgumentError("registration: no stages");
  for (const double stage_m : stages_m) {
    options.max_correspondence_m = stage_m;
    options.kernel_scale_m = stage_m / 3.0;
    result = Register(source_points, target, T, options);
    if (!result.ok()) return result;
    T = result->T_target_source;
  }
  return result;
}

}  // namespace mapserver::registration
