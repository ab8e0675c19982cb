// Scans with per-point dynamic-type ground truth from the real labelled data sets, as training
// (dynamics estimators) and evaluation (mapeval) consume them:
// - KITTI tracking (`kitti-tracking-0000`): 3 classes, track boxes -> points, each track moving or
//   parked by its world-frame speed (ch. 7.4.1); outside the camera view = not labelled.
// - SemanticKITTI (`kitti00-semantic-mini`): 3 classes from the .label classes; unlabeled and
//   outlier points are not labelled.
// - KITTI object (`kitti-object-2frames`): 2 classes (static / dynamic) from the boxes grown 0.4 m
//   horizontally (ch. 4.4.4, 5.4.1); outside the camera view or in DontCare = not labelled.
// - SqueezeSeg range images (`squeezeseg-kitti-raw`): 2 classes, car / pedestrian / cyclist =
//   dynamic; only the front ~90 deg exist.
// In 2-class sets `truth` is kMovable for "dynamic" (moving and parked are not distinguished).
// Thread-safety: plain value types; the loaders use their own worker threads.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

#include "common/dynamic_probabilities.h"
#include "common/pose.h"
#include "common/scan.h"
#include "common/status.h"

namespace mapserver::readers {

struct LabelledScan {
  int index = 0;   // 0-based position in the loaded sequence; the map's scan index is index + 1
  int frame = -1;  // frame number in its data set (seeds per-scan randomness)
  std::string dataset;  // "kitti-tracking-0000", "kitti00-semantic-mini", ...
  bool two_class = false;  // truth only tells static from dynamic (kMovable = dynamic)
  bool has_pose = true;    // T_map_sensor is meaningful (a sequence with poses)
  double timestamp_s = 0.0;
  Transform3d T_map_sensor = Transform3d::Identity();
  std::vector<PointXYZI> points_sensor;
  std::vector<DynamicType> truth;  // per point
  // Per point: 1 when `truth` is ground truth (see the data set notes above).
  std::vector<uint8_t> labelled;
  // Per point the synthetic object it hit (synthetic scene only; empty for real data).
  std::vector<int16_t> object;
  // Per point, filled by whoever estimates (evaluation tools).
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
// LabelTrackingFrame (tracks classified moving/parked from the OXTS poses), removes the ground if
// asked. T_map_sensor = pose of the Velodyne in the Velodyne frame of the sequence's first scan.
// Errors: those of the readers; INVALID_ARGUMENT for bad options.
StatusOr<std::vector<LabelledScan>> LoadKittiTracking(const std::string& root,
                                                      const KittiLoadOptions& options,
                                                      KittiSequenceInfo* info = nullptr);

// `root`/velodyne/NNNNNN.bin + labels/NNNNNN.label + poses.txt + calib.txt (all frames found).
// T_map_sensor from the camera poses through calib's Tr; timestamps 0.1 s apart. A frame without
// a .label file is loaded with no labelled point (it still serves as motion history).
StatusOr<std::vector<LabelledScan>> LoadSemanticKitti(const std::string& root);

// `root`/velodyne/NNNNNN.bin + label_2/NNNNNN.txt + calib/NNNNNN.txt; boxes grown `grow_m`.
StatusOr<std::vector<LabelledScan>> LoadKittiObject(const std::string& root, double grow_m = 0.4);

// `root`/samples/*.npy: one scan per file from its valid pixels (x, y, z, intensity scaled to the
// KITTI 0..1 range as stored), all valid pixels labelled.
StatusOr<std::vector<LabelledScan>> LoadSqueezeSeg(const std::string& root);

// Per type, how many labelled points the scans hold.
std::array<size_t, kNumDynamicTypes> CountLabelled(const std::vector<LabelledScan>& scans);

}  // namespace mapserver::readers
