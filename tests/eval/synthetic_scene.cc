#include "tests/eval/synthetic_scene.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <numbers>

namespace mapserver::eval {
namespace {

constexpr double kInf = std::numeric_limits<double>::infinity();

// Every axis-aligned face lies in the middle of a 0.2 m cell (x.x1 .. x.x9 never on a multiple of
// 0.2), so that hits on a face do not straddle two cells by rounding.
// Car geometry: 4.4 m x 1.8 m, body from 0.2 m above the ground to 1.4 m above it.
constexpr double kCarLength = 4.4;
constexpr double kCarWidth = 1.8;
constexpr double kCarBottom = kGroundZ + 0.2;
constexpr double kCarTop = kGroundZ + 1.4;
constexpr double kCarAParkX = 24.1, kCarAY = 4.6;
constexpr double kCarBParkX = 18.1, kCarBY = -4.6;
constexpr double kCarASpeed = 3.0;  // m per scan while arriving
constexpr double kCarBSpeed = 5.0;  // m per scan while leaving

constexpr double kPedRadius = 0.3;
constexpr double kPedHeight = 1.8;
constexpr double kPed1X = 30.0, kPed2X = 34.0;
constexpr double kSidewalkY = 6.0;

constexpr double kSensorStep = 0.5;  // m per scan until the sensor stops

const Eigen::AlignedBox3d kFacadeLeft(Eigen::Vector3d(-40.1, 7.1, kGroundZ), Eigen::Vector3d(140.1, 8.1, kGroundZ + 12));
const Eigen::AlignedBox3d kFacadeRight(Eigen::Vector3d(-40.1, -8.1, kGroundZ), Eigen::Vector3d(140.1, -7.1, kGroundZ + 12));

Eigen::AlignedBox3d CarAt(double x, double y) {
  return {Eigen::Vector3d(x - kCarLength / 2, y - kCarWidth / 2, kCarBottom),
          Eigen::Vector3d(x + kCarLength / 2, y + kCarWidth / 2, kCarTop)};
}

// Entry distance of a ray into an axis-aligned box (slab method); kInf when missed. The sensor is
// never inside a box.
double RayBox(const Eigen::Vector3d& o, const Eigen::Vector3d& d, const Eigen::AlignedBox3d& box) {
  double t0 = 0.0, t1 = kInf;
  for (int a = 0; a < 3; ++a) {
    if (d[a] == 0.0) {
      if (o[a] < box.min()[a] || o[a] > box.max()[a]) return kInf;
      continue;
    }
    double ta = (box.min()[a] - o[a]) / d[a];
    double tb = (box.max()[a] - o[a]) / d[a];
    if (ta > tb) std::swap(ta, tb);
    t0 = std::max(t0, ta);
    t1 = std::min(t1, tb);
    if (t0 > t1) return kInf;
  }
  return t0;
}

// Entry distance into a vertical cylinder standing on the ground (side or top cap).
double RayCylinder(const Eigen::Vector3d& o, const Eigen::Vector3d& d, const Eigen::Vector2d& c,
                   double radius, double z0, double z1) {
  double best = kInf;
  const double dx = o.x() - c.x(), dy = o.y() - c.y();
  const double a = d.x() * d.x() + d.y() * d.y();
  if (a > 0.0) {
    const double b = 2.0 * (dx * d.x() + dy * d.y());
    const double cc = dx * dx + dy * dy - radius * radius;
    const double disc = b * b - 4.0 * a * cc;
    if (disc >= 0.0) {
      const double t = (-b - std::sqrt(disc)) / (2.0 * a);
      const double z = o.z() + t * d.z();
      if (t > 0.0 && z >= z0 && z <= z1) best = t;
    }
  }
  if (d.z() < 0.0 && o.z() > z1) {
    const double t = (z1 - o.z()) / d.z();
    const double px = o.x() + t * d.x() - c.x(), py = o.y() + t * d.y() - c.y();
    if (px * px + py * py <= radius * radius) best = std::min(best, t);
  }
  return best;
}

}  // namespace

const char* SyntheticObjectName(int object) {
  switch (object) {
    case kGroundObject: return "ground";
    case kFacadeLeftObject: return "facade_left";
    case kFacadeRightObject: return "facade_right";
    case kCarArrivingObject: return "car_a_arrives_parks_at_20";
    case kCarLeavingObject: return "car_b_parked_leaves_at_40";
    case kPedestrian1Object: return "pedestrian_1";
    case kPedestrian2Object: return "pedestrian_2";
    default: return "none";
  }
}

Transform3d SyntheticStreet::SensorPose(int scan) const {
  Transform3d T = Transform3d::Identity();
  const int moving_scans = std::min(scan, kSensorStopsScan) - 1;
  T.translation() = Eigen::Vector3d(kSensorStep * std::max(moving_scans, 0), 0.0,
                                    kGroundZ + options_.sensor.height_m);
  return T;
}

DynamicType SyntheticStreet::TypeOf(int object, int scan) const {
  switch (object) {
    case kCarArrivingObject:
      return scan < kCarParksScan ? DynamicType::kMoving : DynamicType::kMovable;
    case kCarLeavingObject:
      return scan < kCarLeavesScan ? DynamicType::kMovable : DynamicType::kMoving;
    case kPedestrian1Object:
    case kPedestrian2Object:
      return scan >= kPedestriansStartScan && scan <= kPedestriansEndScan ? DynamicType::kMoving
                                                                          : DynamicType::kMovable;
    default: return DynamicType::kStatic;
  }
}

std::optional<Eigen::AlignedBox3d> SyntheticStreet::CarBox(int object, int scan) const {
  if (object == kCarArrivingObject) {
    if (scan < kCarArrivesScan) return std::nullopt;
    const int to_go = std::max(kCarParksScan - scan, 0);
    return CarAt(kCarAParkX + kCarASpeed * to_go, kCarAY);
  }
  if (object == kCarLeavingObject) {
    const int gone = std::max(scan - (kCarLeavesScan - 1), 0);
    return CarAt(kCarBParkX + kCarBSpeed * gone, kCarBY);
  }
  return std::nullopt;
}

Eigen::Vector2d SyntheticStreet::PedestrianXY(int object, int scan) const {
  const double f = std::clamp(static_cast<double>(scan - kPedestriansStartScan) /
                                  (kPedestriansEndScan - kPedestriansStartScan),
                              0.0, 1.0);
  if (object == kPedestrian1Object) return {kPed1X, -kSidewalkY + 2.0 * kSidewalkY * f};
  return {kPed2X, kSidewalkY - 2.0 * kSidewalkY * f};
}

std::optional<RayHit> SyntheticStreet::CastRay(int scan, const Eigen::Vector3d& o,
                                               const Eigen::Vector3d& d) const {
  double best = kInf;
  int object = -1;
  const auto consider = [&](double t, int id) {
    if (t < best) {
      best = t;
      object = id;
    }
  };
  if (d.z() < 0.0) consider((kGroundZ - o.z()) / d.z(), kGroundObject);
  consider(RayBox(o, d, kFacadeLeft), kFacadeLeftObject);
  consider(RayBox(o, d, kFacadeRight), kFacadeRightObject);
  for (int car : {kCarArrivingObject, kCarLeavingObject}) {
    if (const auto box = CarBox(car, scan)) consider(RayBox(o, d, *box), car);
  }
  for (int ped : {kPedestrian1Object, kPedestrian2Object}) {
    consider(RayCylinder(o, d, PedestrianXY(ped, scan), kPedRadius, kGroundZ, kGroundZ + kPedHeight), ped);
  }
  if (object < 0 || best > options_.sensor.max_range_m) return std::nullopt;
  return RayHit{best, object, TypeOf(object, scan)};
}

LabelledScan SyntheticStreet::MakeScan(int scan) const {
  const SyntheticSensor& s = options_.sensor;
  LabelledScan out;
  out.index = scan - 1;
  out.frame = scan;
  out.T_map_sensor = SensorPose(scan);
  const Eigen::Vector3d origin = out.T_map_sensor.translation();
  const size_t rays = static_cast<size_t>(s.beams) * static_cast<size_t>(s.azimuth_steps);
  out.points_sensor.reserve(rays);
  for (int b = 0; b < s.beams; ++b) {
    const double el_deg = s.beams == 1 ? s.elevation_min_deg
                                       : s.elevation_min_deg + (s.elevation_max_deg - s.elevation_min_deg) *
                                                                   b / (s.beams - 1);
    const double el = el_deg * std::numbers::pi / 180.0;
    for (int a = 0; a < s.azimuth_steps; ++a) {
      const double az = 2.0 * std::numbers::pi * a / s.azimuth_steps;
      const Eigen::Vector3d dir(std::cos(el) * std::cos(az), std::cos(el) * std::sin(az), std::sin(el));
      const std::optional<RayHit> hit = CastRay(scan, origin, out.T_map_sensor.linear() * dir);
      if (!hit) continue;
      const Eigen::Vector3d p = hit->range_m * dir;
      out.points_sensor.push_back(
          {static_cast<float>(p.x()), static_cast<float>(p.y()), static_cast<float>(p.z()), 0.5f});
      out.truth.push_back(hit->type);
      out.labelled.push_back(1);
      out.object.push_back(static_cast<int16_t>(hit->object));
    }
  }
  return out;
}

std::vector<LabelledScan> SyntheticStreet::MakeSequence() const {
  std::vector<LabelledScan> scans;
  scans.reserve(static_cast<size_t>(std::max(options_.num_scans, 0)));
  for (int k = 1; k <= options_.num_scans; ++k) scans.push_back(MakeScan(k));
  return scans;
}

}  // namespace mapserver::eval
