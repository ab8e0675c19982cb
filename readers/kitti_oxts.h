// KITTI raw OXTS GPS/IMU records (`oxts/timestamps.txt` + `oxts/data/NNNNNNNNNN.txt`) and their
// conversion to metric poses as in the KITTI devkit (`convertOxtsToPose`).
// Frames: `imu` (OXTS unit: x forward, y left, z up); `world` (the devkit's Mercator frame: x east,
// y north, z up [m], scale from the first record); `imu0` (imu of the first record).
// Thread-safety: plain value types and free functions.
#pragma once

#include <string>
#include <string_view>
#include <vector>

#include "common/pose.h"
#include "common/status.h"

namespace mapserver::readers {

// One OXTS line (30 values; see the drive's dataformat.txt) plus its time stamp.
struct OxtsRecord {
  double timestamp_s = 0.0;  // seconds since the Unix epoch, the timestamps.txt line read as UTC
  double lat_deg = 0.0;
  double lon_deg = 0.0;
  double alt_m = 0.0;
  double roll_rad = 0.0;   // 0 = level, positive = left side up
  double pitch_rad = 0.0;  // 0 = level, positive = front down
  double yaw_rad = 0.0;    // 0 = east, positive = counter-clockwise
  double vn_mps = 0.0;     // towards north
  double ve_mps = 0.0;     // towards east
  double vf_mps = 0.0;     // forward, parallel to the earth surface
  double vl_mps = 0.0;     // leftward, parallel to the earth surface
  double vu_mps = 0.0;     // upward
  double ax_mps2 = 0.0;    // vehicle front
  double ay_mps2 = 0.0;    // vehicle left
  double az_mps2 = 0.0;    // vehicle top (dataformat.txt misnames it `ay`)
  double af_mps2 = 0.0;    // forward
  double al_mps2 = 0.0;    // leftward
  double au_mps2 = 0.0;    // upward
  double wx_radps = 0.0;
  double wy_radps = 0.0;
  double wz_radps = 0.0;
  double wf_radps = 0.0;  // around the forward axis
  double wl_radps = 0.0;  // around the leftward axis
  double wu_radps = 0.0;  // around the upward axis
  double pos_accuracy_m = 0.0;
  double vel_accuracy_mps = 0.0;
  int navstat = 0;  // 4 = RTK
  int numsats = 0;
  int posmode = 0;
  int velmode = 0;
  int orimode = 0;
};

inline constexpr size_t kOxtsValuesPerLine = 30;

// Parses one `YYYY-MM-DD hh:mm:ss[.fffffffff]` time as UTC into seconds since the Unix epoch.
// Errors: INVALID_ARGUMENT (the message names `name`, `line` and `offset`).
StatusOr<double> ParseKittiTimestamp(std::string_view text, const std::string& name, size_t line,
                                     uint64_t offset);

// Reads `timestamps.txt`, one time per line (blank lines skipped). Errors name line and offset.
StatusOr<std::vector<double>> ReadKittiTimestamps(const std::string& path);

// Parses one OXTS data line (exactly 30 numbers; the five integer fields may be written as
// "4.000"). Errors: INVALID_ARGUMENT / DATA_LOSS naming `name`, line and offset.
StatusOr<OxtsRecord> ParseOxtsLine(std::string_view content, const std::string& name);

// Reads an OXTS folder: `dir/timestamps.txt` and `dir/data/%010d.txt` for each of its lines.
// Errors: NOT_FOUND for a missing timestamps or data file; the errors of the parsers above.
StatusOr<std::vector<OxtsRecord>> ReadKittiOxtsDir(const std::string& dir);

// Mercator scale of the devkit: cos(lat_deg · π / 180).
double OxtsMercatorScale(double lat_deg);

// Pose of the IMU in the Mercator world frame for one record, with the devkit's formulas:
// tx = s·lon·π·6378137/180, ty = s·6378137·ln(tan((90+lat)·π/360)), tz = alt,
// R = Rz(yaw)·Ry(pitch)·Rx(roll).
Transform3d OxtsToWorldPose(const OxtsRecord& record, double mercator_scale);

struct OxtsPoses {
  double mercator_scale = 1.0;          // from the first record's latitude
  std::vector<Transform3d> T_world_imu;  // absolute, in the Mercator frame [m]
  std::vector<Transform3d> T_imu0_imu;   // relative to the first record
};

// Poses of every record; the scale comes from the FIRST record. Empty input gives empty poses.
OxtsPoses OxtsToPoses(const std::vector<OxtsRecord>& records);

// Velodyne poses from IMU poses: T_w_velo = T_w_imu · inv(Tr_imu_to_velo), with
// Tr_imu_to_velo = T_velo_imu (IMU -> Velodyne). Works for either world frame above.
std::vector<Transform3d> VelodynePosesFromImuPoses(const std::vector<Transform3d>& T_w_imu,
                                                   const Transform3d& T_velo_imu);

}  // namespace mapserver::readers
