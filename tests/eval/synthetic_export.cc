#include "tests/eval/synthetic_export.h"

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "readers/kitti_velodyne.h"

namespace mapserver::eval {
namespace {

Status WriteText(const std::string& path, const std::string& text) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out << text;
  out.close();
  if (!out) return UnavailableError(path + ": cannot write");
  return Status::Ok();
}

// One poses.txt line: the row-major 3x4 [R|t] of `T`.
std::string PoseLine(const Transform3d& T) {
  std::ostringstream line;
  line.precision(9);
  line << std::scientific;
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 4; ++c) line << (r == 0 && c == 0 ? "" : " ") << T.matrix()(r, c);
  }
  line << "\n";
  return line.str();
}

}  // namespace

Status WriteSyntheticStreetAsKittiOdometry(const SyntheticStreet& street, const std::string& dir) {
  std::error_code error;
  std::filesystem::create_directories(std::filesystem::path(dir) / "velodyne", error);
  if (error) return UnavailableError(dir + ": cannot create: " + error.message());
  std::string poses;
  for (int scan = 1; scan <= street.options().num_scans; ++scan) {
    const LabelledScan labelled = street.MakeScan(scan);
    Scan out;
    out.points_sensor = labelled.points_sensor;
    char name[32];
    std::snprintf(name, sizeof(name), "%06d.bin", scan - 1);
    MAPSERVER_RETURN_IF_ERROR(
        readers::WriteKittiVelodyneBin((std::filesystem::path(dir) / "velodyne" / name).string(), out));
    poses += PoseLine(street.SensorPose(scan));
  }
  MAPSERVER_RETURN_IF_ERROR(WriteText((std::filesystem::path(dir) / "poses.txt").string(), poses));
  MAPSERVER_RETURN_IF_ERROR(WriteText((std::filesystem::path(dir) / "calib.txt").string(),
                                      "Tr: 1 0 0 0 0 1 0 0 0 0 1 0\n"));
  return WriteText((std::filesystem::path(dir) / "README.txt").string(),
                   "SYNTHETIC data: the street scene of mapeval (tests/eval/synthetic_scene.h), ray cast like a\n"
                   "64-beam LiDAR, written as a KITTI odometry folder by `mapeval synthetic-scene`. Not a\n"
                   "recording of anything real.\n");
}

}  // namespace mapserver::eval
