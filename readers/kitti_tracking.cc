#include "readers/kitti_tracking.h"

#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <system_error>

#include "readers/file_util.h"
#include "readers/kitti_velodyne.h"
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
  if (raw_layout) {
    std::snprintf(name, sizeof(name), "%010d.bin", frame);
    return root + "/velodyne_points/data/" + name;
  }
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
  StatusOr<Scan> scan = raw_layout ? ReadKittiVelodyneBin(ScanPath(frame)) : ReadKittiTrackingScan(ScanPath(frame));
  if (!scan.ok()) return scan.status();
  scan->sensor_id = "velodyne";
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

namespace {

// The frame numbers of `dir`'s NNNNNNNNNN<ext> files (PCDs also as .pcd.xz), ascending and unique.
StatusOr<std::vector<int>> ListScanFrames(const std::string& dir, const std::string& ext) {
  namespace fs = std::filesystem;
  std::vector<int> frames;
  std::error_code ec;
  for (fs::directory_iterator it(dir, ec), end; !ec && it != end; it.increment(ec)) {
    std::string name = it->path().filename().string();
    if (ext == ".pcd" && name.ends_with(".pcd.xz")) name.resize(name.size() - 3);
    if (!name.ends_with(ext)) continue;
    const std::optional<int64_t> frame = ParseInt64(name.substr(0, name.size() - ext.size()));
    if (!frame || *frame < 0 || *frame > 1000000000) continue;
    frames.push_back(static_cast<int>(*frame));
  }
  if (ec) return NotFoundError(dir + ": cannot list the folder: " + ec.message() + " (at byte offset 0)");
  std::sort(frames.begin(), frames.end());
  frames.erase(std::unique(frames.begin(), frames.end()), frames.end());
  return frames;
}

// The OXTS records of `oxts_dir`, their timestamps and the Velodyne poses through the sequence's
// T_velo_imu.
Status ReadOxtsAndPoses(const std::string& oxts_dir, KittiTrackingSequence* seq) {
  StatusOr<std::vector<OxtsRecord>> oxts = ReadKittiOxtsDir(oxts_dir);
  if (!oxts.ok()) return oxts.status();
  seq->oxts = std::move(*oxts);
  for (const OxtsRecord& r : seq->oxts) seq->timestamps_s.push_back(r.timestamp_s);
  const OxtsPoses poses = OxtsToPoses(seq->oxts);
  seq->T_world_velo = VelodynePosesFromImuPoses(poses.T_imu0_imu, *seq->calib.T_velo_imu);
  return Status::Ok();
}

}  // namespace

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
    StatusOr<std::vector<int>> frames = ListScanFrames(pcd_dir, ".pcd");
    if (!frames.ok()) return frames.status();
    seq.scan_frames = std::move(*frames);

    const std::string calib_path = root + "/calib/" + sequence + ".txt";
    StatusOr<KittiCalib> calib = ReadKittiCalib(calib_path);
    if (!calib.ok()) return calib.status();
    if (!calib->T_velo_imu) {
      return InvalidArgumentError(calib_path + ": missing key 'Tr_imu_to_velo', needed for OXTS poses "
                                  "(at byte offset 0)");
    }
    seq.calib = *calib;
    const std::string labels_path = root + "/label_02/" + sequence + ".txt";
    if (fs::exists(labels_path, ec)) {
      StatusOr<std::vector<KittiObjectLabel>> labels = ReadKittiTrackingLabels(labels_path);
      if (!labels.ok()) return labels.status();
      seq.labels = std::move(*labels);
      seq.has_labels = true;
    }
    MAPSERVER_RETURN_IF_ERROR(ReadOxtsAndPoses(oxts_dir, &seq));
    return seq;
  });
}

StatusOr<KittiTrackingSequence> OpenKittiRawDrive(const std::string& root) {
  using Result = StatusOr<KittiTrackingSequence>;
  return GuardExceptions<Result>(root, [&]() -> Result {
    namespace fs = std::filesystem;
    KittiTrackingSequence seq;
    seq.root = root;
    seq.raw_layout = true;
    seq.sequence = fs::path(root).lexically_normal().filename().string();
    if (seq.sequence.empty()) seq.sequence = fs::path(root).lexically_normal().parent_path().filename().string();
    const std::string scan_dir = root + "/velodyne_points/data";
    StatusOr<std::vector<int>> frames = ListScanFrames(scan_dir, ".bin");
    if (!frames.ok()) return frames.status();
    if (frames->empty()) return NotFoundError(scan_dir + ": no NNNNNNNNNN.bin scans (at byte offset 0)");
    seq.scan_frames = std::move(*frames);
    std::error_code ec;
    std::string calib_path = root + "/calib_imu_to_velo.txt";
    if (!fs::exists(calib_path, ec)) calib_path = (fs::path(root).lexically_normal().parent_path() / "calib_imu_to_velo.txt").string();
    if (!fs::exists(calib_path, ec)) {
      return NotFoundError(root + ": no calib_imu_to_velo.txt in the drive folder or its parent (the day's "
                                  "calibration, as KITTI publishes it) (at byte offset 0)");
    }
    StatusOr<KittiKeyValues> kv = ReadKittiKeyValueFile(calib_path);
    if (!kv.ok()) return kv.status();
    StatusOr<const KittiCalibEntry*> rotation = kv->Find({"R"}, 9);
    if (!rotation.ok()) return rotation.status();
    StatusOr<const KittiCalibEntry*> translation = kv->Find({"T"}, 3);
    if (!translation.ok()) return translation.status();
    Transform3d T_velo_imu = Transform3d::Identity();
    for (int r = 0; r < 3; ++r) {
      for (int col = 0; col < 3; ++col) {
        T_velo_imu.matrix()(r, col) = (*rotation)->values[static_cast<size_t>(3 * r + col)];
      }
      T_velo_imu.matrix()(r, 3) = (*translation)->values[static_cast<size_t>(r)];
    }
    seq.calib.T_velo_imu = T_velo_imu;
    const std::string oxts_dir = root + "/oxts";
    if (!fs::is_directory(oxts_dir, ec)) return NotFoundError(oxts_dir + ": no OXTS folder (at byte offset 0)");
    MAPSERVER_RETURN_IF_ERROR(ReadOxtsAndPoses(oxts_dir, &seq));
    return seq;
  });
}

StatusOr<KittiTrackingSequence> OpenKittiDrive(const std::string& root) {
  namespace fs = std::filesystem;
  std::error_code ec;
  if (fs::is_directory(root + "/velodyne_points/data", ec)) return OpenKittiRawDrive(root);
  std::string sequence = "0000";
  std::vector<std::string> calibs;
  for (fs::directory_iterator it(root + "/calib", ec), end; !ec && it != end; it.increment(ec)) {
    if (it->path().extension() == ".txt") calibs.push_back(it->path().stem().string());
  }
  if (calibs.size() == 1) sequence = calibs.front();
  return OpenKittiTrackingSequence(root, sequence);
}

}  // namespace mapserver::readers
