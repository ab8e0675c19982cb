// Training labels from the map (issue 19, self-supervision): after an unlabelled drive is
// integrated into a multi-class map, each of its points is labelled by what the map saw of its
// cell over the whole drive, with no annotation and no trained estimator involved.
//
// The map is built with every point static (the map's break detection, thesis ch. 7.3.2, only
// needs occupancy to tell a cell that changed), then for the point of scan k in cell c:
//   - dynamic when c was freed after scan k: its segment since the last break holds no hits and
//     at least freed_min_misses misses (and, with free_radius_cells > 0, so do its neighbours).
//     Among dynamic points, `moving` when the occupancy travelled: the cell was hit in a run of at
//     most moving_max_run consecutive scans around k (a gap of one scan allowed); `movable`
//     (label_movable) when it stayed for at least movable_min_run scans and then left; between
//     the two: ignored;
//   Points below ground_z_m (sensor frame) are never dynamic.
//   - static when c holds hits, its segment (since its last break) includes scan k, it was hit
//     in at least static_min_scans scans of the drive and it has at most static_max_miss_ratio
//     times as many misses as hits (a cell a thing only grazed is seen through far more often);
//   - ignored otherwise.
// A parked car that stays for the whole drive looks static to the map: the labels cannot know
// better. The defaults are what measured best on kitti-tracking-0000 scans 0..69 against its real
// labels (models/dynamics/MAP_LABELS.md).
// Thread-safety: plain functions.
#pragma once

#include <array>
#include <cstdint>
#include <span>
#include <string>
#include <vector>

#include "common/dynamic_probabilities.h"
#include "common/status.h"
#include "readers/labelled_scans.h"
#include "server/core/mapping/map_config.h"

namespace mapserver::training {

// One byte per point in a label file: 0 = no label, else 1 + DynamicType.
inline constexpr uint8_t kNoMapLabel = 0;
inline uint8_t MapLabelOf(DynamicType t) { return static_cast<uint8_t>(1 + static_cast<int>(t)); }

struct MapLabelOptions {
  // Freed: the cell and every neighbour within this many cells hold only misses since their last
  // break, at least freed_min_misses of them in the cell (mapping::ReadMapEvidence, kFreeSeen).
  int free_radius_cells = 0;
  double freed_min_misses = 100.0;
  int static_min_scans = 5;
  double static_max_miss_ratio = 10.0;
  int moving_max_run = 3;
  // Points below this height in the sensor frame (the road, for a sensor 1.73 m above it) are
  // never labelled dynamic: road cells seen at grazing angles are seen through far more often than
  // hit, and 62 % of the moving labels were on the road without this rule (MAP_LABELS.md).
  double ground_z_m = -1.5;
  // Movable labels (occupied for movable_min_run scans, then freed) are off by default: on
  // kitti-tracking-0000, whose parked cars stay for the whole drive, 8 % of them were right.
  bool label_movable = false;
  int movable_min_run = 10;
};

struct MapLabelQuality {
  // Per class (static, movable, moving): points given that label, and against the real labels
  // (points with ground truth only): true positives, the label's count there, the truth's count.
  std::array<size_t, kNumDynamicTypes> labelled{};
  std::array<size_t, kNumDynamicTypes> true_positive{};
  std::array<size_t, kNumDynamicTypes> labelled_with_truth{};
  std::array<size_t, kNumDynamicTypes> truth{};
  size_t points = 0;
  size_t ignored = 0;
  double Precision(DynamicType t) const;
  double Recall(DynamicType t) const;  // of the truth's points of class t, the share labelled t
};

// Labels of every point of every scan (scans in time order, with poses), one byte per point.
StatusOr<std::vector<std::vector<uint8_t>>> DeriveMapLabels(std::span<const readers::LabelledScan> scans,
                                                            const mapping::MapConfig& map_config,
                                                            const MapLabelOptions& options);

// The labels' quality against the scans' own ground truth (where `labelled`).
MapLabelQuality CompareWithTruth(std::span<const readers::LabelledScan> scans,
                                 std::span<const std::vector<uint8_t>> labels);

// Label files: `dir`/NNNNNN.label (the scan's frame, 6 digits), one byte per point in the order the
// scan was loaded (kitti tracking with the ground kept).
Status WriteMapLabels(const std::string& dir, std::span<const readers::LabelledScan> scans,
                      std::span<const std::vector<uint8_t>> labels);
// Replaces each scan's truth and `labelled` by its label file (labelled = the byte is not 0). A scan
// without a file keeps no labelled point. INVALID_ARGUMENT when a file's size is not the scan's
// point count (naming the file); NOT_FOUND when `dir` is not a folder.
Status ApplyMapLabels(const std::string& dir, std::vector<readers::LabelledScan>& scans);

}  // namespace mapserver::training
