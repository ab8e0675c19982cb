// Trajectories as CSV in a local East-North-Up frame with a georeference (issue 21: drives whose
// ground truth is not KITTI OXTS):
//
//   # origin: 48.9851176, 8.3939988, 116.33      (lat [deg], lon [deg], alt [m, WGS84 ellipsoid])
//   t_s,x_east_m,y_north_m,yaw_rad
//   0.0,0.0,0.0,1.5708
//
// Other lines starting with '#' and blank lines are skipped. yaw_rad: heading in the ENU frame
// (0 = east, counter-clockwise). Times must increase.
//
// Pose CSVs of replays (`poses.csv` beside a folder of scans, one row per scan in name order)
// also take full 3D poses of the sensor, with the origin line optional:
//
//   t_s,x_m,y_m,z_m,qx,qy,qz,qw
//
// With an origin, x, y, z are east, north, up at it and the quaternion turns the sensor into
// that ENU frame; without, they are in a frame of the user's (e.g. the first scan's).
// Thread-safety: plain functions.
#pragma once

#include <Eigen/Geometry>

#include <optional>
#include <string>
#include <vector>

#include "common/status.h"

namespace mapserver::readers {

struct EnuTrajectoryPose {
  double t_s = 0.0;
  double x_east_m = 0.0;
  double y_north_m = 0.0;
  double yaw_rad = 0.0;
};

struct EnuTrajectory {
  double origin_lat_deg = 0.0;
  double origin_lon_deg = 0.0;
  double origin_alt_m = 0.0;
  std::vector<EnuTrajectoryPose> poses;
};

struct PoseCsvRow {
  double t_s = 0.0;
  Eigen::Vector3d position_m = Eigen::Vector3d::Zero();
  Eigen::Quaterniond rotation = Eigen::Quaterniond::Identity();  // unit
  double yaw_rad = 0.0;  // planar rows: as written; 3D rows: the heading of the rotated x axis
};

struct PoseCsv {
  struct Origin {
    double lat_deg = 0.0, lon_deg = 0.0, alt_m = 0.0;
  };
  std::optional<Origin> origin;
  std::vector<PoseCsvRow> rows;
};

// Either layout above (`t_s,x_east_m,y_north_m,yaw_rad` rows get z 0 and the yaw's rotation).
// Errors: NOT_FOUND for a missing file; INVALID_ARGUMENT naming the line for a bad origin or
// header, a row without its finite numbers, a quaternion of norm below 0.5 or a time that does
// not increase.
StatusOr<PoseCsv> ReadPoseCsv(const std::string& path);

// Errors: NOT_FOUND for a missing file; INVALID_ARGUMENT naming the line for a missing origin or
// header, a row without 4 finite numbers, or a time that does not increase.
StatusOr<EnuTrajectory> ReadEnuTrajectoryCsv(const std::string& path);

}  // namespace mapserver::readers
