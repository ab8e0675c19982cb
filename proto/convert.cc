#include "proto/convert.h"

#include <cmath>
#include <string>

namespace mapserver::proto {

StatusOr<Transform3d> TransformFromProto(const v1::Transform& t, std::string_view field) {
  const std::string f(field);
  const v1::Vector3& p = t.translation_m();
  if (!std::isfinite(p.x()) || !std::isfinite(p.y()) || !std::isfinite(p.z())) {
    return InvalidArgumentError(f + ".translation_m: every component must be finite");
  }
  const v1::Quaternion& q = t.rotation();
  if (!std::isfinite(q.w()) || !std::isfinite(q.x()) || !std::isfinite(q.y()) || !std::isfinite(q.z())) {
    return InvalidArgumentError(f + ".rotation: every component must be finite");
  }
  const double norm = std::sqrt(q.w() * q.w() + q.x() * q.x() + q.y() * q.y() + q.z() * q.z());
  if (std::abs(norm - 1.0) > 1e-3) {
    return InvalidArgumentError(f + ".rotation: expected a unit quaternion (norm within 1e-3 of 1), got norm " +
                                std::to_string(norm));
  }
  Transform3d T = Transform3d::Identity();
  T.linear() = Eigen::Quaterniond(q.w() / norm, q.x() / norm, q.y() / norm, q.z() / norm).toRotationMatrix();
  T.translation() = Eigen::Vector3d(p.x(), p.y(), p.z());
  return T;
}

v1::Transform TransformToProto(const Transform3d& T) {
  v1::Transform out;
  out.mutable_translation_m()->set_x(T.translation().x());
  out.mutable_translation_m()->set_y(T.translation().y());
  out.mutable_translation_m()->set_z(T.translation().z());
  const Eigen::Quaterniond q(T.linear());
  out.mutable_rotation()->set_w(q.w());
  out.mutable_rotation()->set_x(q.x());
  out.mutable_rotation()->set_y(q.y());
  out.mutable_rotation()->set_z(q.z());
  return out;
}

}  // namespace mapserver::proto
