// Ground truth and metrics for the road classifier (thesis ch. 3.3.3): per-point road labels from
// SemanticKITTI classes, cell labels by majority, and road / non-road accuracy and per-class IoU
// (eq. 2.11) over cells.
// Thread-safety: free functions without shared state.
#pragma once

#include <cstddef>
#include <cstdint>
#include <span>
#include <string>
#include <vector>

#include "server/core/localization/road_features.h"

namespace mapserver::localization {

enum class RoadLabel : uint8_t { kIgnore = 0, kNonRoad = 1, kRoad = 2 };

// SemanticKITTI class -> road label. Road: 40 road, 44 parking, 60 lane-marking (paint on the
// road surface; SemanticKITTI's own 19-class mapping merges it into road). Ignored: 0 unlabeled,
// 1 outlier. Everything else observed is non-road, deliberately including 48 sidewalk, 49
// other-ground and 72 terrain: the map's road network is the vehicle network, a sidewalk is not on
// it. Cars (10) standing on the road are non-road too: the scan does not see road there.
RoadLabel RoadLabelOfSemanticKittiClass(uint16_t semantic_class);

// Per cell of `grid` (same order as grid.cells): road when at least half of its labelled points are
// road, kIgnore when fewer than `min_labelled_points` of its points are labelled.
// `point_labels` has one entry per input point of the grid (grid.point_cell.size()); a size
// mismatch gives all-kIgnore.
std::vector<RoadLabel> LabelCells(const RoadFeatureGrid& grid, std::span<const RoadLabel> point_labels,
                                  int min_labelled_points);

struct RoadMetrics {
  size_t cells = 0;  // cells with a label (kIgnore cells are not counted)
  size_t true_road = 0, false_road = 0, true_non_road = 0, false_non_road = 0;
  double accuracy = 0.0;
  double iou_road = 0.0;      // TP / (TP + FP + FN) of the road class
  double iou_non_road = 0.0;  // same for non-road
  double mean_iou = 0.0;
  double road_share = 0.0;          // of the labelled cells
  double majority_accuracy = 0.0;   // always predicting this set's majority class
  std::string ToString() const;     // one line
};

// Road predicted where p_road >= 0.5. Sizes must match (else all zero).
RoadMetrics EvaluateRoad(std::span<const float> p_road, std::span<const RoadLabel> truth);

// Sums of the counts of several evaluations (metrics recomputed from the sums).
RoadMetrics CombineRoadMetrics(std::span<const RoadMetrics> parts);

}  // namespace mapserver::localization
