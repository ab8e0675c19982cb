#include "readers/kitti_tracking.h"

#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <system_error>

#include "readers/file_util.h"
#include "readers/pcd.h"

namespace mapserver::readers {

bool DropTrailingZeroPoint(Scan* scan) {
  if (scan->points_sensor.empty()) return false;
  const PointXYZI& p = scan->points_sensor.back();
  if (p.x != 0.f || p.y != 0.f || p.z != 0.f || p.intensity != 0.f) return false;
  const bool had_ring = scan->has_ring();
  scan->points_sensor.pop_back();
  if (had_ring) scan->ring.pop_back();
  return true;
}

StatusOr<Scan> ReadKittiTrackingScan(const std::string& path) {
  StatusOr<Scan> scan = ReadPcd(path);
  if (!scan.ok()) return scan.status();
  DropTrailingZeroPoint(&*scan);
  scan->sensor_id = "velodyne";
  return scan;
}

std::string KittiTrackingSequence::ScanPath(int frame) const {
  char name[32];
  std::snprintf(name, sizeof(name), "%010d.pcd", frame);
  const std::string plain = root + "/pcd/" + name;
  std::error_code ec;
  if (!std::filesystem::exists(plain + ".xz", ec) && std::filesystem::exists(plain, ec)) return plain;
  return plain + ".xz";
}

StatusOr<Scan> KittiTrackingSequence::ReadScan(int frame) const {
  if (!std::binary_search(scan_frames.begin(), scan_frames.end(), frame)) {
    return NotFoundError(ScanPath(frame) + ": sequence has no scan for frame " + std::to_string(frame) +
                         " (at byte offset 0)");
  }
  StatusOr<Scan> scan = ReadKittiTrackingScan(ScanPath(frame));
  if (!scan.ok()) return scan.status();
  if (frame >= 0 && static_cast<size_t>(frame) < timestamps_s.size()) {
    scan->timestamp_s = timestamps_s[static_cast<size_t>(frame)];
  }
  return scan;
}

Transform3d KittiTrackingSequence::T_velo_a_velo_b(int a, int b) const {
  const Transform3d& T_w_a = T_world_velo.at(static_cast<size_t>(a));
  const Transform3d& T_w_b = T_world_velo.at(static_cast<size_t>(b));
  Transform3d T;
  T.matrix() = T_w_a.matrix().inverse() * T_w_b.matrix();
  return T;
}

StatusOr<KittiTrackingSequence> OpenKittiTrackingSequence(const std::string& root,
                                                          const std::string& sequence) {
  using Result = StatusOr<KittiTrackingSequence>;
  return GuardExceptions<Result>(root, [&]() -> Result {
    namespace fs = std::filesystem;
    KittiTrackingSequence seq;
    seq.root = root;
    seq.sequence = sequence;
    std::error_code ec;
    const std::string pcd_dir = root + "/pcd";
    std::string oxts_dir;
    for (fs::directory_iterator it(root, ec), end; !ec && it != end; it.increment(ec)) {
      const std::string name = it->path().filename().string();
      if (name.rfind("oxts", 0) == 0 && it->is_directory(ec)) {
        if (!oxts_dir.empty()) {
          return InvalidArgumentError(root + ": more than one oxts* folder (at byte offset 0)");
        }
        oxts_dir = it->path().string();
      }
    }
    if (ec) return NotFoundError(root + ": cannot list the folder: " + ec.message() + " (at byte offset 0)");
    if (oxts_dir.empty()) return NotFoundError(root + ": no oxts* folder (at byte offset 0)");
    for (fs::directory_iterator it(pcd_dir, ec), end; !ec && it != end; it.increment(ec)) {
      std::string name = it->path().filename().string();
      if (name.size() > 3 && name.ends_with(".xz")) name.resize(name.size() - 3);
      if (!name.ends_with(".pcd")) continue;
      const std::optional<int64_t> frame = ParseInt64(name.substr(0, name.size() - 4));
      if (!frame || *frame < 0 || *frame > 1000000000) continue;
      seq.scan_frames.push_back(static_cast<int>(*frame));
    }
    if (ec) return NotFoundError(pcd_dir + ": cannot list the folder: " + ec.message() + " (at byte offset 0)");
    std::sort(seq.scan_frames.begin(), seq.scan_frames.end());
    seq.scan_frames.erase(std::unique(seq.scan_frames.begin(), seq.scan_frames.end()), seq.scan_frames.end());

    const std::string calib_path = root + "/calib/" + sequence + ".txt";
    StatusOr<KittiCalib> calib = ReadKittiCalib(calib_path);
    if (!calib.ok()) return calib.status();
    if (!calib->T_velo_imu) {
      return InvalidArgumentError(calib_path + ": missing key 'Tr_imu_to_velo', needed for OXTS poses "
                                  "(at byte offset 0)");
    }
    seq.calib = *calib;
    StatusOr<std::vector<KittiObjectLabel>> labels =
        ReadKittiTrackingLabels(root + "/label_02/" + sequence + ".txt");
    if (!labels.ok()) return labels.status();
    seq.labels = std::move(*labels);
    StatusOr<std::vector<OxtsRecord>> oxts = ReadKittiOxtsDir(oxts_dir);
    if (!oxts.ok()) return oxts.status();
    seq.oxts = std::move(*oxts);
    for (const OxtsRecord& r : seq.oxts) seq.timestamps_s.push_back(r.timestamp_s);
    const OxtsPoses poses = OxtsToPoses(seq.oxts);
    seq.T_world_velo = VelodynePosesFromImuPoses(poses.T_imu0_imu, *seq.calib.T_velo_imu);
    return seq;
  });
}

}  // namespace mapserver::readers
