// KITTI odometry benchmark: ground-truth `poses.txt` and `calib.txt` of a sequence.
// Thread-safety: free functions without shared state.
#pragma once

#include <array>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "readers/kitti_calib.h"
#include "common/pose.h"
#include "common/status.h"

namespace mapserver::readers {

// Reads `poses.txt`: one line per frame, 12 numbers = row-major 3x4 [R|t] of cam0 of frame i in
// cam0 of frame 0 (translation in metres), i.e. element i is T_cam0first_cam0(i). Blank lines are
// skipped. Errors: NOT_FOUND for a missing file; INVALID_ARGUMENT for a line without exactly 12
// numbers (DATA_LOSS when it is the unterminated last line, i.e. a cut file), naming line and
// byte offset.
StatusOr<std::vector<Transform3d>> ReadKittiOdometryPoses(const std::string& path);
StatusOr<std::vector<Transform3d>> ParseKittiOdometryPoses(std::string_view content,
                                                           const std::string& name);

// The odometry `calib.txt` of a sequence.
struct KittiOdometryCalib {
  // `Tr`: Velodyne -> cam0.
  Transform3d T_cam0_velo = Transform3d::Identity();
  // P0..P3 (rectified cam0 -> pixels of camera i) when the file has them.
  std::array<std::optional<Matrix34d>, 4> P;
};

// Reads `calib.txt` (`KEY: values` lines). `Tr` is required; P0..P3 are read when present and
// other keys are ignored. Errors: NOT_FOUND for a missing file; INVALID_ARGUMENT for a missing
// `Tr` (names the end-of-file offset) or a malformed line (names line and offset).
StatusOr<KittiOdometryCalib> ReadKittiOdometryCalib(const std::string& path);
StatusOr<KittiOdometryCalib> ParseKittiOdometryCalib(std::string_view content,
                                                     const std::string& name);

// LiDAR poses from camera poses: T_velo0_velo(i) = inv(Tr) · P_i · Tr (all 4x4), the pose of the
// Velodyne at frame i in the Velodyne frame of frame 0, with Tr = T_cam0_velo.
std::vector<Transform3d> LidarPosesFromCameraPoses(const std::vector<Transform3d>& T_cam0first_cam0,
                                                   const Transform3d& T_cam0_velo);

}  // namespace mapserver::readers
