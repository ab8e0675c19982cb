// The API's map frame for geodetic data: East-North-Up at the map's origin (common.proto: x east,
// y north, z up, metres, on the WGS84 tangent plane there), and the conversion of GNSS fixes and
// GNSS/INS poses into it with GeographicLib's LocalCartesian, the projection the server uses for
// `base_geodetic`, OSM roads and routes. A client that sends ScanFrame.t_map_sensor from GNSS/INS
// poses converts them with this (as `mapctl replay` does for KITTI OXTS); sending them in another
// frame (e.g. relative to the first INS pose) gives a map that no road or lat/lon lines up with.
//
// Frames: `map` (ENU at origin()), `enu_local` (ENU at the pose's own position), `base` (the body
// the INS measures: x forward, y left, z up).
// Thread-safety: immutable after creation; copies share the projection and may be used from
// several threads.
#pragma once

#include <memory>

#include "client/ingest_session.h"
#include "client/map_client.h"
#include "common/pose.h"
#include "common/status.h"

namespace mapserver::client {

// A GNSS/INS pose of the robot body (e.g. one KITTI OXTS record): where it is and how it is
// oriented in the ENU frame at that place, R_enu_local_base = Rz(yaw) · Ry(pitch) · Rx(roll).
struct InsPose {
  Geodetic position;
  double roll_rad = 0.0;   // about x (forward); positive: left side up
  double pitch_rad = 0.0;  // about y (left); positive: front down
  double yaw_rad = 0.0;    // about z (up); 0: x points east, positive counter-clockwise
};

// R_enu_local_base of `pose` (its angles only).
Eigen::Matrix3d LocalEnuRotation(const InsPose& pose);

// The farthest a converted point may lie from the map origin [m]. Beyond it the tangent plane
// is more than ~800 m above the ground and map z no longer means height; a point that far is
// almost always a map created with the wrong origin (e.g. the 0, 0, 0 default), so it is an
// error rather than a silently useless map.
inline constexpr double kMaxDistanceFromMapOriginM = 100e3;

class EnuMapFrame {
 public:
  // INVALID_ARGUMENT naming `<field>.lat_deg` / `.lon_deg` / `.alt_m` when the origin is not
  // finite or outside [-90, 90] / [-180, 180].
  static StatusOr<EnuMapFrame> AtOrigin(const Geodetic& origin, const std::string& field = "origin");

  const Geodetic& origin() const { return origin_; }

  // p_map [m] of a geodetic point. Errors: INVALID_ARGUMENT naming `field` for a point that is not
  // finite or out of range; FAILED_PRECONDITION naming `map_origin` when it lies farther than
  // kMaxDistanceFromMapOriginM from the origin (the message gives both points and the distance).
  StatusOr<Eigen::Vector3d> ToMap(const Geodetic& point, const std::string& field = "position") const;

  // The geodetic point of map coordinates [m] (the inverse of ToMap).
  Geodetic ToGeodetic(const Eigen::Vector3d& p_map) const;

  // The rotation from the ENU frame at `point` into the map frame (R_map_enu_local; GeographicLib's
  // LocalCartesian::Forward matrix). The identity at the origin; away from it it turns by the
  // meridian convergence (about 0.01 deg per km east-west at 49 deg latitude).
  Eigen::Matrix3d R_map_enu_local(const Geodetic& point) const;

  // T_map_base of a GNSS/INS pose: translation ToMap(position), rotation
  // R_map_enu_local(position) · LocalEnuRotation(pose). Errors: those of ToMap; INVALID_ARGUMENT
  // naming `field`.roll_rad / pitch_rad / yaw_rad for an angle that is not finite.
  StatusOr<Transform3d> T_map_base(const InsPose& pose, const std::string& field = "pose") const;
  // The same for a base whose orientation in the local ENU frame is a rotation matrix (an
  // INS's quaternion); `R_enu_local_base` must be a rotation. Errors: those of ToMap.
  StatusOr<Transform3d> T_map_base(const Geodetic& position, const Eigen::Matrix3d& R_enu_local_base,
                                   const std::string& field = "pose") const;

 private:
  struct Impl;
  EnuMapFrame(Geodetic origin, std::shared_ptr<const Impl> impl)
      : origin_(origin), impl_(std::move(impl)) {}

  Geodetic origin_;
  std::shared_ptr<const Impl> impl_;
};

// IngestSession helpers for GNSS/INS robots.

// The map frame to send a session's poses in: ENU at the map's origin (SessionAccepted.map_origin)
// or, when the map has none yet, at `origin_if_none` (pass the fix of the first frame you send:
// the server takes the first GNSS fix it receives as the map's origin). Errors: those of
// EnuMapFrame::AtOrigin.
StatusOr<EnuMapFrame> SessionMapFrame(const IngestSession& session, const Geodetic& origin_if_none);

// Fills `frame`'s GNSS fix (ScanFrame.gnss: the pose's position, `horizontal_stddev_m`) and its
// T_map_sensor = map.T_map_base(pose) · frame->T_base_sensor (so set T_base_sensor first). Errors:
// those of T_map_base; INVALID_ARGUMENT naming `horizontal_stddev_m` unless it is finite and > 0.
Status SetPoseFromIns(const EnuMapFrame& map, const InsPose& pose, double horizontal_stddev_m,
                      IngestFrame* frame);

}  // namespace mapserver::client
