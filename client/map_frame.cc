#include "client/map_frame.h"

#include <GeographicLib/LocalCartesian.hpp>

#include <cmath>
#include <cstdio>
#include <string>
#include <utility>
#include <vector>

namespace mapserver::client {
namespace {

Status CheckGeodetic(const Geodetic& p, const std::string& field) {
  if (!std::isfinite(p.lat_deg) || std::abs(p.lat_deg) > 90.0) {
    return InvalidArgumentError(field + ".lat_deg: expected a finite number in [-90, 90], got " +
                                std::to_string(p.lat_deg));
  }
  if (!std::isfinite(p.lon_deg) || std::abs(p.lon_deg) > 180.0) {
    return InvalidArgumentError(field + ".lon_deg: expected a finite number in [-180, 180], got " +
                                std::to_string(p.lon_deg));
  }
  if (!std::isfinite(p.alt_m)) {
    return InvalidArgumentError(field + ".alt_m: must be finite, got " + std::to_string(p.alt_m));
  }
  return Status::Ok();
}

std::string Describe(const Geodetic& p) {
  char text[96];
  std::snprintf(text, sizeof(text), "(%.7f, %.7f, %.2f m)", p.lat_deg, p.lon_deg, p.alt_m);
  return text;
}

}  // namespace

struct EnuMapFrame::Impl {
  GeographicLib::LocalCartesian local;
};

Eigen::Matrix3d LocalEnuRotation(const InsPose& pose) {
  return (Eigen::AngleAxisd(pose.yaw_rad, Eigen::Vector3d::UnitZ()) *
          Eigen::AngleAxisd(pose.pitch_rad, Eigen::Vector3d::UnitY()) *
          Eigen::AngleAxisd(pose.roll_rad, Eigen::Vector3d::UnitX()))
      .toRotationMatrix();
}

StatusOr<EnuMapFrame> EnuMapFrame::AtOrigin(const Geodetic& origin, const std::string& field) {
  MAPSERVER_RETURN_IF_ERROR(CheckGeodetic(origin, field));
  auto impl = std::make_shared<Impl>(
      Impl{GeographicLib::LocalCartesian(origin.lat_deg, origin.lon_deg, origin.alt_m)});
  return EnuMapFrame(origin, std::move(impl));
}

StatusOr<Eigen::Vector3d> EnuMapFrame::ToMap(const Geodetic& point, const std::string& field) const {
  MAPSERVER_RETURN_IF_ERROR(CheckGeodetic(point, field));
  Eigen::Vector3d p_map;
  impl_->local.Forward(point.lat_deg, point.lon_deg, point.alt_m, p_map.x(), p_map.y(), p_map.z());
  if (!(p_map.norm() <= kMaxDistanceFromMapOriginM)) {
    return FailedPreconditionError(
        "map_origin: " + field + " " + Describe(point) + " lies " +
        std::to_string(static_cast<long long>(std::llround(p_map.norm() / 1000.0))) +
        " km from the map's origin " + Describe(origin_) +
        "; the map frame is ENU at the origin and holds data within " +
        std::to_string(static_cast<int>(kMaxDistanceFromMapOriginM / 1000.0)) +
        " km of it: create the map with an origin near the data (mapctl maps create --origin)");
  }
  return p_map;
}

Geodetic EnuMapFrame::ToGeodetic(const Eigen::Vector3d& p_map) const {
  Geodetic g;
  impl_->local.Reverse(p_map.x(), p_map.y(), p_map.z(), g.lat_deg, g.lon_deg, g.alt_m);
  return g;
}

Eigen::Matrix3d EnuMapFrame::R_map_enu_local(const Geodetic& point) const {
  double x = 0.0, y = 0.0, z = 0.0;
  std::vector<double> m(9);
  impl_->local.Forward(point.lat_deg, point.lon_deg, point.alt_m, x, y, z, m);
  // Row-major; v_map = M · v_enu_local (LocalCartesian.hpp).
  Eigen::Matrix3d R;
  R << m[0], m[1], m[2], m[3], m[4], m[5], m[6], m[7], m[8];
  return R;
}

StatusOr<Transform3d> EnuMapFrame::T_map_base(const InsPose& pose, const std::string& field) const {
  for (const auto& [name, value] : {std::pair{"roll_rad", pose.roll_rad},
                                    std::pair{"pitch_rad", pose.pitch_rad},
                                    std::pair{"yaw_rad", pose.yaw_rad}}) {
    if (!std::isfinite(value)) {
      return InvalidArgumentError(field + "." + name + ": must be finite, got " +
                                  std::to_string(value));
    }
  }
  return T_map_base(pose.position, LocalEnuRotation(pose), field);
}

StatusOr<Transform3d> EnuMapFrame::T_map_base(const Geodetic& position, const Eigen::Matrix3d& R_enu_local_base,
                                              const std::string& field) const {
  StatusOr<Eigen::Vector3d> p_map = ToMap(position, field + ".position");
  if (!p_map.ok()) return p_map.status();
  Transform3d T = Transform3d::Identity();
  T.linear() = R_map_enu_local(position) * R_enu_local_base;
  T.translation() = *p_map;
  return T;
}

StatusOr<EnuMapFrame> SessionMapFrame(const IngestSession& session, const Geodetic& origin_if_none) {
  if (const std::optional<Geodetic> origin = session.map_origin()) {
    return EnuMapFrame::AtOrigin(*origin, "session_accepted.map_origin");
  }
  return EnuMapFrame::AtOrigin(origin_if_none, "origin_if_none");
}

Status SetPoseFromIns(const EnuMapFrame& map, const InsPose& pose, double horizontal_stddev_m,
                      IngestFrame* frame) {
  if (!std::isfinite(horizontal_stddev_m) || horizontal_stddev_m <= 0.0) {
    return InvalidArgumentError("horizontal_stddev_m: expected a finite number > 0, got " +
                                std::to_string(horizontal_stddev_m));
  }
  StatusOr<Transform3d> T_map_base = map.T_map_base(pose);
  if (!T_map_base.ok()) return T_map_base.status();
  frame->T_map_sensor = *T_map_base * frame->T_base_sensor;
  frame->gnss = GnssFix{pose.position, horizontal_stddev_m};
  return Status::Ok();
}

}  // namespace mapserver::client
