#include "tests/eval/pose_sets.h"

#include <algorithm>
#include <filesystem>
#include <memory>

#include "readers/kitti_odometry.h"
#include "readers/kitti_tracking.h"
#include "readers/kitti_velodyne.h"

namespace mapserver::eval {

namespace fs = std::filesystem;

StatusOr<PoseSet> LoadPoseSet(const std::string& name, const std::string& dir, const std::string& format) {
  std::error_code ec;
  if (!fs::is_directory(dir, ec)) return NotFoundError("--set " + name + ": " + dir + " is not a folder");
  PoseSet set{name, dir, format, "", {}, {}, {}};
  if (format == "kitti-tracking") {
    StatusOr<readers::KittiTrackingSequence> seq = readers::OpenKittiDrive(dir);
    if (!seq.ok()) return seq.status();
    auto shared = std::make_shared<readers::KittiTrackingSequence>(std::move(*seq));
    for (const int f : shared->scan_frames) {
      set.T_first_sensor.push_back(shared->T_velo_a_velo_b(shared->scan_frames[0], f));
      set.timestamps_s.push_back(shared->timestamps_s[static_cast<size_t>(f)]);
    }
    set.read = [shared](size_t i) { return shared->ReadScan(shared->scan_frames[i]); };
    set.truth = "OXTS poses (GPS/INS) through the IMU-to-Velodyne calibration";
    return set;
  }
  if (format == "kitti-odometry") {
    std::vector<std::string> files;
    for (fs::directory_iterator it(dir + "/velodyne", ec), end; !ec && it != end; it.increment(ec)) {
      if (it->path().extension() == ".bin") files.push_back(it->path().string());
    }
    std::sort(files.begin(), files.end());
    if (files.empty()) return NotFoundError("--set " + name + ": " + dir + "/velodyne has no .bin scans");
    StatusOr<std::vector<Transform3d>> camera = readers::ReadKittiOdometryPoses(dir + "/poses.txt");
    if (!camera.ok()) return camera.status();
    StatusOr<readers::KittiOdometryCalib> calib = readers::ReadKittiOdometryCalib(dir + "/calib.txt");
    if (!calib.ok()) return calib.status();
    const std::vector<Transform3d> T_velo0_velo = readers::LidarPosesFromCameraPoses(*camera, calib->T_cam0_velo);
    if (T_velo0_velo.size() < files.size()) {
      return InvalidArgumentError(dir + "/poses.txt: " + std::to_string(T_velo0_velo.size()) + " poses for " +
                                  std::to_string(files.size()) + " scans");
    }
    set.T_first_sensor.assign(T_velo0_velo.begin(), T_velo0_velo.begin() + static_cast<long>(files.size()));
    for (size_t i = 0; i < files.size(); ++i) set.timestamps_s.push_back(0.1 * static_cast<double>(i));  // 10 Hz
    set.read = [files](size_t i) { return readers::ReadKittiVelodyneBin(files[i]); };
    set.truth = "poses.txt (camera 0) through calib.txt's Tr";
    return set;
  }
  return InvalidArgumentError("--set " + name + ": unknown format \"" + format + "\" (kitti-tracking, kitti-odometry)");
}

StatusOr<PoseSet> LoadPoseSetSpec(const std::string& spec) {
  const size_t eq = spec.find('='), colon = spec.rfind(':');
  if (eq == std::string::npos || eq == 0 || colon == std::string::npos || colon < eq + 2) {
    return InvalidArgumentError("--set: expected NAME=DIR:FORMAT, got \"" + spec + "\"");
  }
  return LoadPoseSet(spec.substr(0, eq), spec.substr(eq + 1, colon - eq - 1), spec.substr(colon + 1));
}

std::vector<std::string> DefaultPoseSetSpecs(const std::string& data_dir) {
  return {"kitti-tracking-0000=" + data_dir + "/kitti-tracking-0000:kitti-tracking",
          "kitti00-semantic-mini=" + data_dir + "/kitti00-semantic-mini:kitti-odometry"};
}

}  // namespace mapserver::eval
