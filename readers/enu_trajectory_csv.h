// Trajectories as CSV in a local East-North-Up frame with a georeference (issue 21: drives whose
// ground truth is not KITTI OXTS):
//
//   # origin: 48.9851176, 8.3939988, 116.33      (lat [deg], lon [deg], alt [m, WGS84 ellipsoid])
//   t_s,x_east_m,y_north_m,yaw_rad
//   0.0,0.0,0.0,1.5708
//
// Other lines starting with '#' and blank lines are skipped. yaw_rad: heading in the ENU frame
// (0 = east, counter-clockwise). Times must increase.
// Thread-safety: plain functions.
#pragma once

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

// Errors: NOT_FOUND for a missing file; INVALID_ARGUMENT naming the line for a missing origin or
// header, a row without 4 finite numbers, or a time that does not increase.
StatusOr<EnuTrajectory> ReadEnuTrajectoryCsv(const std::string& path);

}  // namespace mapserver::readers
