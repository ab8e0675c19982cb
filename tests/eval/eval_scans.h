// Scans with per-point ground truth, as every evaluation of mapeval consumes them: real scans of
// `kitti-tracking-0000` labelled from the tracking boxes, or the synthetic street scene
// (synthetic_scene.h). The measurement source adds the per-point probabilities.
// Thread-safety: plain value types; LoadKittiTracking uses its own worker threads.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

#include "server/core/dynamic_probabilities.h"
#include "server/core/pose.h"
#include "server/core/scan.h"
#include "server/core/status.h"
#include "tests/eval/dynamics_source.h"

namespace mapserver::eval {

struct LabelledScan {
  int index = 0;   // 0-based position in the loaded sequence; the map's scan index is index + 1
  int frame = -1;  // KITTI frame number, or the synthetic scan number; seeds the noise
  Transform3d T_map_sensor = Transform3d::Identity();
  std::vector<PointXYZI> points_sensor;
  std::vector<DynamicType> truth;  // per point
  // Per point: 1 when `truth` is ground truth. KITTI: inside the camera view (the labelled area)
  // and not in a DontCare region; points elsewhere are marked static but are not labelled.
  std::vector<uint8_t> labelled;
  // Per point the synthetic object it hit (synthetic scene only; empty for KITTI).
  std::vector<int16_t> object;
  // Per point, from the measurement source (ApplySource).
  std::vector<DynamicProbabilities> probabilities;
  size_t ground_points_removed = 0;
};

struct KittiLoadOptions {
  int first_scan = 0;   // index into the sequence's scan frames (0 = frame 54)
  int num_scans = 100;  // clamped to what is there
  int stride = 1;       // every stride-th scan
  // The thesis removed the ground for the mapping experiments (ch. 7.4.5): points below
  // ground_z_m in the sensor frame are dropped (the HDL-64 sits 1.73 m above the road).
  bool remove_ground = true;
  double ground_z_m = -1.5;
  double box_grow_m = 0.0;  // added to box length and width when labelling (readers::BoxPointTester)
  int threads = 2;
};

struct KittiSequenceInfo {
  std::string root;
  std::vector<int> frames;   // frames loaded
  size_t tracks = 0;
  size_t moving_tracks = 0;
};

// Reads the scans of `root` (a kitti-tracking folder), labels every point with
// readers::LabelTrackingFrame (tracks classified moving/parked from the OXTS poses), removes the
// ground if asked. T_map_sensor = pose of the Velodyne in the Velodyne frame of the sequence's
// first scan. Errors: those of the readers; INVALID_ARGUMENT for bad options.
StatusOr<std::vector<LabelledScan>> LoadKittiTracking(const std::string& root,
                                                      const KittiLoadOptions& options,
                                                      KittiSequenceInfo* info = nullptr);

// Fills `probabilities` of every scan from `source` (scan id = frame).
void ApplySource(const DynamicsSource& source, std::vector<LabelledScan>& scans);

// Per type, how many labelled points the scans hold.
std::array<size_t, kNumDynamicTypes> CountLabelled(const std::vector<LabelledScan>& scans);

}  // namespace mapserver::eval
