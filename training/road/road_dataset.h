// Labelled road cells from SemanticKITTI frames (`velodyne/NNNNNN.bin` + `labels/NNNNNN.label`)
// for training and evaluating the road classifier (server/core/localization/road_classifier.h).
// Data is read in place. Thread-safety: free functions without shared state.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

#include "server/core/localization/road_features.h"
#include "server/core/localization/road_training.h"
#include "common/scan.h"
#include "common/status.h"

namespace mapserver::localization {

struct RoadFrame {
  int frame = 0;
  std::vector<PointXYZI> points_sensor;
  std::vector<RoadLabel> point_labels;  // RoadLabelOfSemanticKittiClass per point
};

// Reads frame `frame` of a SemanticKITTI sequence folder. Errors: those of the readers (NOT_FOUND
// for a missing scan or label file, DATA_LOSS / INVALID_ARGUMENT for bad sizes).
StatusOr<RoadFrame> LoadSemanticKittiRoadFrame(const std::string& root, int frame);

// The frame as a sensor of `beams` beams over the HDL-64's field of view would have seen it:
// every 64/beams-th ring kept (dynamics::PointsOfEveryNthRow), with the points' labels; DERIVED
// data (issue 19). INVALID_ARGUMENT unless `beams` divides 64.
StatusOr<RoadFrame> WithFewerBeams(const RoadFrame& frame, int beams);

// The frame's cells in the grid (KITTI mount, KittiTBaseVelodyne) with their labels
// (LabelCells with min_labelled_points = grid.min_points_per_cell).
struct LabelledRoadCells {
  RoadFeatureGrid grid;
  std::vector<RoadLabel> labels;  // per grid cell
  // Rows of the labelled cells only (kIgnore dropped): features row-major and 0/1 labels.
  std::vector<float> features;
  std::vector<uint8_t> is_road;
  std::vector<float> range_m;  // per row: horizontal distance of the cell centre from the robot
};
StatusOr<LabelledRoadCells> LabelledCellsOfFrame(const RoadFrame& frame, const RoadGridOptions& grid);

}  // namespace mapserver::localization
