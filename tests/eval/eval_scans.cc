#include "tests/eval/eval_scans.h"

#include <algorithm>
#include <atomic>
#include <map>
#include <mutex>
#include <thread>

#include "readers/kitti_boxes.h"
#include "readers/kitti_tracking.h"

namespace mapserver::eval {

StatusOr<std::vector<LabelledScan>> LoadKittiTracking(const std::string& root,
                                                      const KittiLoadOptions& options,
                                                      KittiSequenceInfo* info) {
  if (options.first_scan < 0 || options.num_scans < 1 || options.stride < 1 || options.threads < 1) {
    return InvalidArgumentError("kitti load: need first_scan >= 0, num_scans >= 1, stride >= 1, threads >= 1");
  }
  StatusOr<readers::KittiTrackingSequence> seq = readers::OpenKittiTrackingSequence(root);
  if (!seq.ok()) return seq.status();
  if (seq->scan_frames.empty()) return NotFoundError(root + ": no scans");
  const std::map<int, readers::TrackMotion> tracks =
      readers::ClassifyTracks(seq->labels, seq->calib, seq->T_world_velo, seq->timestamps_s);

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
      const readers::FrameDynamicLabels labels = readers::LabelTrackingFrame(
          *scan, readers::LabelsOfFrame(seq->labels, frame), seq->calib, tracks, options.box_grow_m);
      LabelledScan& out = scans[i];
      out.index = static_cast<int>(i);
      out.frame = frame;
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
        out.labelled.push_back(labels.in_camera_fov[k] && !labels.ignore[k] ? 1 : 0);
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

void ApplySource(const DynamicsSource& source, std::vector<LabelledScan>& scans) {
  for (LabelledScan& s : scans) {
    s.probabilities = source.Estimate(s.points_sensor, s.truth, static_cast<uint64_t>(s.frame));
  }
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

}  // namespace mapserver::eval
