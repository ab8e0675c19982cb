// The real sets the evaluations of poses run on (issue 20): scans with their true sensor poses,
// KITTI tracking drives (OXTS through the IMU-to-Velodyne calibration; also raw drives) and KITTI
// odometry folders (velodyne/ + poses.txt + calib.txt).
// Thread-safety: a PoseSet's reader may be called from one thread at a time.
#pragma once

#include <functional>
#include <string>
#include <vector>

#include "common/pose.h"
#include "common/scan.h"
#include "common/status.h"

namespace mapserver::eval {

struct PoseSet {
  std::string name, dir, format, truth;
  std::vector<Transform3d> T_first_sensor;  // true sensor poses in the first scan's frame
  std::vector<double> timestamps_s;        // per scan (KITTI odometry folders: 10 Hz from 0)
  std::function<StatusOr<Scan>(size_t)> read;
};

// `format`: kitti-tracking or kitti-odometry. Errors name `--set NAME`: NOT_FOUND for a missing
// folder or scans, INVALID_ARGUMENT for an unknown format or fewer poses than scans, and the
// readers' errors.
StatusOr<PoseSet> LoadPoseSet(const std::string& name, const std::string& dir, const std::string& format);
// "NAME=DIR:FORMAT" (a --set flag's value); INVALID_ARGUMENT when it is not of that form.
StatusOr<PoseSet> LoadPoseSetSpec(const std::string& spec);
// The shared kitti-tracking-0000 and kitti00-semantic-mini of `data_dir`, as specs.
std::vector<std::string> DefaultPoseSetSpecs(const std::string& data_dir);

}  // namespace mapserver::eval
