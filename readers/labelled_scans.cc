#include "readers/labelled_scans.h"

#include <algorithm>
#include <atomic>
#include <filesystem>
#include <map>
#include <mutex>
#include <thread>

#include "readers/kitti_boxes.h"
#include "readers/kitti_calib.h"
#include "readers/kitti_odometry.h"
#include "readers/kitti_tracking.h"
#include "readers/kitti_velodyne.h"
#include "readers/semantic_kitti.h"
#include "readers/squeezeseg_npy.h"

namespace mapserver::readers {
namespace {

// Sorted stems of the files in `dir` ending with `ext`.
StatusOr<std::vector<std::string>> StemsWithExtension(const std::string& dir, const std::string& ext) {
  std::error_code ec;
  if (!std::filesystem::is_directory(dir, ec)) return NotFoundError(dir + ": no such folder");
  std::vector<std::string> stems;
  for (const auto& entry : std::filesystem::directory_iterator(dir, ec)) {
    const std::string name = entry.path().filename().string();
    if (name.size() > ext.size() && name.compare(name.size() - ext.size(), ext.size(), ext) == 0) {
      stems.push_back(name.substr(0, name.size() - ext.size()));
    }
  }
  if (ec) return InternalError(dir + ": " + ec.message());
  std::sort(stems.begin(), stems.end());
  if (stems.empty()) return NotFoundError(dir + ": no *" + ext + " files");
  return stems;
}

int FrameNumber(const std::string& stem) {
  int frame = 0;
  for (char ch : stem) {
    if (ch >= '0' && ch <= '9') frame = frame * 10 + (ch - '0');
  }
  return frame;
}

}  // namespace

StatusOr<std::vector<LabelledScan>> LoadKittiTracking(const std::string& root,
                                                      const KittiLoadOptions& options,
                                                      KittiSequenceInfo* info) {
  if (options.first_scan < 0 || options.num_scans < 1 || options.stride < 1 || options.threads < 1) {
    return InvalidArgumentError("kitti load: need first_scan >= 0, num_scans >= 1, stride >= 1, threads >= 1");
  }
  StatusOr<KittiTrackingSequence> seq = OpenKittiDrive(root);
  if (!seq.ok()) return seq.status();
  if (seq->scan_frames.empty()) return NotFoundError(root + ": no scans");
  const std::map<int, TrackMotion> tracks =
      ClassifyTracks(seq->labels, seq->calib, seq->T_world_velo, seq->timestamps_s);

  std::vector<int> frames;
  for (size_t i = static_cast<size_t>(options.first_scan);
       i < seq->scan_frames.size() && frames.size() < static_cast<size_t>(options.num_scans);
       i += static_cast<size_t>(options.stride)) {
    frames.push_back(seq->scan_frames[i]);
  }
  if (frames.empty()) return InvalidArgumentError("kitti load: first_scan beyond the sequence");
  const int first_frame = seq->scan_frames.front();
  if (static_cast<size_t>(seq->scan_frames.back()) >= seq->T_world_velo.size()) {
    return InvalidArgumentError(root + ": fewer OXTS poses than scan frames");
  }
  const Transform3d T_map_world = seq->T_world_velo[static_cast<size_t>(first_frame)].inverse();

  std::vector<LabelledScan> scans(frames.size());
  std::atomic<size_t> next{0};
  std::mutex error_mutex;
  Status error = Status::Ok();
  const auto work = [&] {
    for (size_t i = next++; i < frames.size(); i = next++) {
      const int frame = frames[i];
      StatusOr<Scan> scan = seq->ReadScan(frame);
      if (!scan.ok()) {
        std::lock_guard lock(error_mutex);
        error = scan.status();
        return;
      }
      const FrameDynamicLabels labels = LabelTrackingFrame(
          *scan, LabelsOfFrame(seq->labels, frame), seq->calib, tracks, options.box_grow_m);
      LabelledScan& out = scans[i];
      out.index = static_cast<int>(i);
      out.frame = frame;
      out.dataset = "kitti-tracking-" + seq->sequence;
      out.timestamp_s = seq->timestamps_s[static_cast<size_t>(frame)];
      out.T_map_sensor = T_map_world * seq->T_world_velo[static_cast<size_t>(frame)];
      out.points_sensor.reserve(scan->size());
      out.truth.reserve(scan->size());
      out.labelled.reserve(scan->size());
      for (size_t k = 0; k < scan->size(); ++k) {
        const PointXYZI& p = scan->points_sensor[k];
        if (options.remove_ground && static_cast<double>(p.z) < options.ground_z_m) {
          ++out.ground_points_removed;
          continue;
        }
        out.points_sensor.push_back(p);
        out.truth.push_back(labels.type[k]);
        out.labelled.push_back(seq->has_labels && labels.in_camera_fov[k] && !labels.ignore[k] ? 1 : 0);
      }
    }
  };
  std::vector<std::thread> workers;
  for (int t = 1; t < options.threads; ++t) workers.emplace_back(work);
  work();
  for (std::thread& t : workers) t.join();
  if (!error.ok()) return error;

  if (info != nullptr) {
    info->root = root;
    info->frames = frames;
    info->tracks = tracks.size();
    info->moving_tracks = static_cast<size_t>(
        std::count_if(tracks.begin(), tracks.end(), [](const auto& t) { return t.second.moving; }));
  }
  return scans;
}

std::array<size_t, kNumDynamicTypes> CountLabelled(const std::vector<LabelledScan>& scans) {
  std::array<size_t, kNumDynamicTypes> n{};
  for (const LabelledScan& s : scans) {
    for (size_t i = 0; i < s.truth.size(); ++i) {
      if (s.labelled[i]) ++n[static_cast<size_t>(s.truth[i])];
    }
  }
  return n;
}

StatusOr<std::vector<LabelledScan>> LoadSemanticKitti(const std::string& root) {
  StatusOr<std::vector<std::string>> stems = StemsWithExtension(root + "/velodyne", ".bin");
  if (!stems.ok()) return stems.status();
  StatusOr<std::vector<Transform3d>> cam = ReadKittiOdometryPoses(root + "/poses.txt");
  if (!cam.ok()) return cam.status();
  StatusOr<KittiOdometryCalib> calib = ReadKittiOdometryCalib(root + "/calib.txt");
  if (!calib.ok()) return calib.status();
  const std::vector<Transform3d> T_velo0_velo = LidarPosesFromCameraPoses(*cam, calib->T_cam0_velo);
  std::vector<LabelledScan> scans;
  for (const std::string& stem : *stems) {
    const int frame = FrameNumber(stem);
    if (frame < 0 || static_cast<size_t>(frame) >= T_velo0_velo.size()) {
      return InvalidArgumentError(root + "/poses.txt: no pose for frame " + stem);
    }
    StatusOr<Scan> scan = ReadKittiVelodyneBin(root + "/velodyne/" + stem + ".bin");
    if (!scan.ok()) return scan.status();
    const std::string label_path = root + "/labels/" + stem + ".label";
    std::error_code ec;
    StatusOr<std::vector<SemanticLabel>> labels =
        std::filesystem::exists(label_path, ec)
            ? ReadSemanticKittiLabels(label_path, scan->size())
            : StatusOr<std::vector<SemanticLabel>>(std::vector<SemanticLabel>(scan->size()));  // unlabelled frame
    if (!labels.ok()) return labels.status();
    LabelledScan out;
    out.index = static_cast<int>(scans.size());
    out.frame = frame;
    out.dataset = std::filesystem::path(root).filename().string();
    out.timestamp_s = 0.1 * frame;
    out.T_map_sensor = T_velo0_velo[static_cast<size_t>(frame)];
    out.points_sensor = std::move(scan->points_sensor);
    out.truth.reserve(labels->size());
    out.labelled.reserve(labels->size());
    for (const SemanticLabel& l : *labels) {
      out.truth.push_back(DynamicTypeOfSemanticClass(l.semantic_class));
      out.labelled.push_back(IsUnlabeledSemanticClass(l.semantic_class) ? 0 : 1);
    }
    scans.push_back(std::move(out));
  }
  return scans;
}

StatusOr<std::vector<LabelledScan>> LoadKittiObject(const std::string& root, double grow_m) {
  StatusOr<std::vector<std::string>> stems = StemsWithExtension(root + "/velodyne", ".bin");
  if (!stems.ok()) return stems.status();
  std::vector<LabelledScan> scans;
  for (const std::string& stem : *stems) {
    StatusOr<Scan> scan = ReadKittiVelodyneBin(root + "/velodyne/" + stem + ".bin");
    if (!scan.ok()) return scan.status();
    StatusOr<KittiCalib> calib = ReadKittiCalib(root + "/calib/" + stem + ".txt");
    if (!calib.ok()) return calib.status();
    StatusOr<std::vector<KittiObjectLabel>> boxes = ReadKittiObjectLabels(root + "/label_2/" + stem + ".txt");
    if (!boxes.ok()) return boxes.status();
    const std::vector<int> box_of_point = LabelPointsWithBoxes(*scan, *boxes, *calib, grow_m);
    LabelledScan out;
    out.index = static_cast<int>(scans.size());
    out.frame = FrameNumber(stem);
    out.dataset = std::filesystem::path(root).filename().string();
    out.two_class = true;
    out.has_pose = false;
    out.truth.reserve(scan->size());
    out.labelled.reserve(scan->size());
    for (size_t i = 0; i < scan->size(); ++i) {
      const PointXYZI& p = scan->points_sensor[i];
      const Eigen::Vector3d v(static_cast<double>(p.x), static_cast<double>(p.y), static_cast<double>(p.z));
      const int b = box_of_point[i];
      const bool dynamic = b >= 0 && IsMovableKittiType((*boxes)[static_cast<size_t>(b)].type);
      out.truth.push_back(dynamic ? DynamicType::kMovable : DynamicType::kStatic);
      out.labelled.push_back(InCameraFov(v, *calib) ? 1 : 0);
    }
    out.points_sensor = std::move(scan->points_sensor);
    scans.push_back(std::move(out));
  }
  return scans;
}

StatusOr<std::vector<LabelledScan>> LoadSqueezeSeg(const std::string& root) {
  StatusOr<std::vector<std::string>> stems = StemsWithExtension(root + "/samples", ".npy");
  if (!stems.ok()) return stems.status();
  std::vector<LabelledScan> scans;
  for (const std::string& stem : *stems) {
    StatusOr<SqueezeSegImage> image = ReadSqueezeSegNpy(root + "/samples/" + stem + ".npy");
    if (!image.ok()) return image.status();
    LabelledScan out;
    out.index = static_cast<int>(scans.size());
    out.frame = FrameNumber(stem.substr(stem.rfind('_') + 1));
    out.dataset = std::filesystem::path(root).filename().string();
    out.two_class = true;
    out.has_pose = false;
    out.timestamp_s = 0.1 * out.frame;
    for (int r = 0; r < image->height; ++r) {
      for (int c = 0; c < image->width; ++c) {
        if (!image->IsValid(r, c)) continue;
        out.points_sensor.push_back({image->At(r, c, SqueezeSegChannel::kX), image->At(r, c, SqueezeSegChannel::kY),
                                     image->At(r, c, SqueezeSegChannel::kZ),
                                     image->At(r, c, SqueezeSegChannel::kIntensity)});
        out.truth.push_back(image->Label(r, c) != static_cast<int>(SqueezeSegLabel::kBackground)
                                ? DynamicType::kMovable
                                : DynamicType::kStatic);
        out.labelled.push_back(1);
      }
    }
    scans.push_back(std::move(out));
  }
  return scans;
}

}  // namespace mapserver::readers
