// KITTI calibration text files: lines `KEY: v1 v2 ...` (the colon is optional).
//
// The generic key/value reader serves every KITTI calib flavour; `KittiCalib` is the object /
// tracking benchmark calibration (P0..P3, R0_rect, Tr_velo_to_cam, Tr_imu_to_velo).
// Frames: `velo` (Velodyne: x forward, y left, z up), `cam0` (left grey camera: x right, y down,
// z forward), `rect` (rectified cam0, the frame of KITTI 3D boxes), `imu` (OXTS unit).
// Thread-safety: plain value types and free functions.
#pragma once

#include <Eigen/Core>
#include <Eigen/Geometry>
#include <array>
#include <map>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "common/pose.h"
#include "common/status.h"

namespace mapserver::readers {

using Matrix34d = Eigen::Matrix<double, 3, 4>;

// The numbers after one key, and where the key stood.
struct KittiCalibEntry {
  std::vector<double> values;
  size_t line = 0;      // counts from 1
  uint64_t offset = 0;  // byte offset of the key
  // Not OK when the values are not all numbers (e.g. KITTI raw `calib_time: 09-Jan-2012 ...`);
  // such lines are kept and only fail when their key is asked for.
  Status parse_status;
};

// All keys of a calib file. `path` is kept for error messages.
struct KittiKeyValues {
  std::string path;
  uint64_t size_bytes = 0;
  size_t num_lines = 0;
  bool ends_with_newline = true;
  std::map<std::string, KittiCalibEntry, std::less<>> entries;

  // The entry of the first of `keys` present (spelling variants), with exactly `count` values.
  // Errors: INVALID_ARGUMENT when none is present (names the end-of-file offset), when its
  // values are not numbers (the parse error, naming line and offset) or when the count differs (names line and offset of the key; DATA_LOSS when too few numbers stand on an
  // unterminated last line, i.e. the file was cut).
  StatusOr<const KittiCalibEntry*> Find(const std::vector<std::string_view>& keys,
                                        size_t count) const;
  bool Has(std::string_view key) const { return entries.find(key) != entries.end(); }
};

// Reads `KEY: values` lines (blank lines skipped; a key may appear once). Errors: NOT_FOUND for a
// missing file, INVALID_ARGUMENT for a line without a key or a repeated key, naming line and byte
// offset. Values that are not numbers are reported by Find() for the key that has them.
StatusOr<KittiKeyValues> ReadKittiKeyValueFile(const std::string& path);
StatusOr<KittiKeyValues> ParseKittiKeyValues(std::string_view content, const std::string& name);

// A 3x4 matrix from 12 row-major numbers; a 3x3 from 9.
Matrix34d Matrix34FromRowMajor(const std::vector<double>& v);
Eigen::Matrix3d Matrix3FromRowMajor(const std::vector<double>& v);

// KITTI object (`calib/NNNNNN.txt`) or tracking (`calib/SSSS.txt`) calibration.
struct KittiCalib {
  // P[i] projects homogeneous rectified-cam0 coordinates [m] to pixels of camera i (P2: left
  // colour camera, the one the labels' 2D boxes refer to).
  std::array<Matrix34d, 4> P{Matrix34d::Zero(), Matrix34d::Zero(), Matrix34d::Zero(),
                             Matrix34d::Zero()};
  // R0_rect: cam0 -> rect (rotation up to the file's rounding).
  Eigen::Matrix3d R_rect_cam0 = Eigen::Matrix3d::Identity();
  // Tr_velo_to_cam: velo -> cam0.
  Transform3d T_cam0_velo = Transform3d::Identity();
  // Tr_imu_to_velo: imu -> velo; absent in some object calib files.
  std::optional<Transform3d> T_velo_imu;

  // velo -> rect (R0_rect · Tr_velo_to_cam), and its exact inverse (an affine map, since the
  // file's R0_rect is not exactly orthonormal).
  Eigen::Affine3d T_rect_velo() const;
  Eigen::Affine3d T_velo_rect() const;
};

// Reads an object / tracking calib file. Required keys: P0..P3, R0_rect (or R_rect),
// Tr_velo_to_cam (or Tr_velo_cam); optional: Tr_imu_to_velo (or Tr_imu_velo); the colon after a
// key is optional. Errors: NOT_FOUND for a missing file; INVALID_ARGUMENT naming the missing key
// or the line and offset of a malformed one (DATA_LOSS when the file is cut inside the last line).
StatusOr<KittiCalib> ReadKittiCalib(const std::string& path);
StatusOr<KittiCalib> ParseKittiCalib(std::string_view content, const std::string& name);

}  // namespace mapserver::readers
