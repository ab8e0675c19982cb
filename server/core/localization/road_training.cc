#include "server/core/localization/road_training.h"

#include <algorithm>
#include <cstdio>

namespace mapserver::localization {

RoadLabel RoadLabelOfSemanticKittiClass(uint16_t semantic_class) {
  switch (semantic_class) {
    case 0:   // unlabeled
    case 1:   // outlier
      return RoadLabel::kIgnore;
    case 40:  // road
    case 44:  // parking
    case 60:  // lane-marking
      return RoadLabel::kRoad;
    default:
      return RoadLabel::kNonRoad;
  }
}

std::vector<RoadLabel> LabelCells(const RoadFeatureGrid& grid, std::span<const RoadLabel> point_labels,
                                  int min_labelled_points) {
  std::vector<RoadLabel> out(grid.cells.size(), RoadLabel::kIgnore);
  if (point_labels.size() != grid.point_cell.size()) return out;
  std::vector<int> road(grid.cells.size(), 0), labelled(grid.cells.size(), 0);
  for (size_t i = 0; i < point_labels.size(); ++i) {
    const int32_t c = grid.point_cell[i];
    if (c < 0 || point_labels[i] == RoadLabel::kIgnore) continue;
    ++labelled[static_cast<size_t>(c)];
    if (point_labels[i] == RoadLabel::kRoad) ++road[static_cast<size_t>(c)];
  }
  for (size_t c = 0; c < out.size(); ++c) {
    if (labelled[c] < std::max(1, min_labelled_points)) continue;
    out[c] = 2 * road[c] >= labelled[c] ? RoadLabel::kRoad : RoadLabel::kNonRoad;
  }
  return out;
}

namespace {

RoadMetrics FromCounts(RoadMetrics m) {
  m.cells = m.true_road + m.false_road + m.true_non_road + m.false_non_road;
  if (m.cells == 0) return m;
  const double n = static_cast<double>(m.cells);
  const double tp = static_cast<double>(m.true_road), fp = static_cast<double>(m.false_road);
  const double tn = static_cast<double>(m.true_non_road), fn = static_cast<double>(m.false_non_road);
  m.accuracy = (tp + tn) / n;
  m.iou_road = tp + fp + fn > 0 ? tp / (tp + fp + fn) : 0.0;
  m.iou_non_road = tn + fn + fp > 0 ? tn / (tn + fn + fp) : 0.0;
  m.mean_iou = 0.5 * (m.iou_road + m.iou_non_road);
  m.road_share = (tp + fn) / n;
  m.majority_accuracy = std::max(m.road_share, 1.0 - m.road_share);
  return m;
}

}  // namespace

RoadMetrics EvaluateRoad(std::span<const float> p_road, std::span<const RoadLabel> truth) {
  RoadMetrics m;
  if (p_road.size() != truth.size()) return m;
  for (size_t i = 0; i < truth.size(); ++i) {
    if (truth[i] == RoadLabel::kIgnore) continue;
    const bool predicted = p_road[i] >= 0.5f;
    const bool actual = truth[i] == RoadLabel::kRoad;
    if (predicted && actual) ++m.true_road;
    if (predicted && !actual) ++m.false_road;
    if (!predicted && !actual) ++m.true_non_road;
    if (!predicted && actual) ++m.false_non_road;
  }
  return FromCounts(m);
}

RoadMetrics CombineRoadMetrics(std::span<const RoadMetrics> parts) {
  RoadMetrics m;
  for (const RoadMetrics& p : parts) {
    m.true_road += p.true_road;
    m.false_road += p.false_road;
    m.true_non_road += p.true_non_road;
    m.false_non_road += p.false_non_road;
  }
  return FromCounts(m);
}

std::string RoadMetrics::ToString() const {
  char buf[320];
  std::snprintf(buf, sizeof(buf),
                "cells %zu (road %.1f %%): accuracy %.4f, IoU road %.4f, IoU non-road %.4f, mIoU %.4f, "
                "majority baseline %.4f; TP %zu FP %zu TN %zu FN %zu",
                cells, 100.0 * road_share, accuracy, iou_road, iou_non_road, mean_iou, majority_accuracy, true_road,
                false_road, true_non_road, false_non_road);
  return buf;
}

}  // namespace mapserver::localization
