#include "training/road/road_dataset.h"

#include <cstdio>
#include <string>

#include "readers/kitti_velodyne.h"
#include "readers/semantic_kitti.h"
#include "server/core/dynamics/range_image.h"
#include "server/core/localization/road_classifier.h"

namespace mapserver::localization {

StatusOr<RoadFrame> LoadSemanticKittiRoadFrame(const std::string& root, int frame) {
  char name[32];
  std::snprintf(name, sizeof(name), "%06d", frame);
  StatusOr<Scan> scan = readers::ReadKittiVelodyneBin(root + "/velodyne/" + name + ".bin");
  if (!scan.ok()) return scan.status();
  StatusOr<std::vector<readers::SemanticLabel>> labels =
      readers::ReadSemanticKittiLabels(root + "/labels/" + name + ".label", scan->points_sensor.size());
  if (!labels.ok()) return labels.status();
  RoadFrame out;
  out.frame = frame;
  out.points_sensor = std::move(scan->points_sensor);
  out.point_labels.reserve(labels->size());
  for (const readers::SemanticLabel& l : *labels) out.point_labels.push_back(RoadLabelOfSemanticKittiClass(l.semantic_class));
  return out;
}

StatusOr<RoadFrame> WithFewerBeams(const RoadFrame& frame, int beams) {
  const StatusOr<int> rows_per_beam = dynamics::Hdl64RowsPerBeam(beams);
  if (!rows_per_beam.ok()) return rows_per_beam.status();
  RoadFrame out;
  out.frame = frame.frame;
  for (const size_t i : dynamics::PointsOfEveryNthRow(frame.points_sensor, *rows_per_beam, dynamics::RangeImageConfig{})) {
    out.points_sensor.push_back(frame.points_sensor[i]);
    out.point_labels.push_back(frame.point_labels[i]);
  }
  return out;
}

StatusOr<LabelledRoadCells> LabelledCellsOfFrame(const RoadFrame& frame, const RoadGridOptions& grid) {
  StatusOr<RoadFeatureGrid> g = ComputeRoadFeatures(frame.points_sensor, KittiTBaseVelodyne(), grid);
  if (!g.ok()) return g.status();
  LabelledRoadCells out;
  out.grid = std::move(*g);
  out.labels = LabelCells(out.grid, frame.point_labels, grid.min_points_per_cell);
  for (size_t c = 0; c < out.labels.size(); ++c) {
    if (out.labels[c] == RoadLabel::kIgnore) continue;
    out.features.insert(out.features.end(), out.grid.cells[c].values.begin(), out.grid.cells[c].values.end());
    out.is_road.push_back(out.labels[c] == RoadLabel::kRoad ? 1 : 0);
    out.range_m.push_back(static_cast<float>(out.grid.cells[c].center_base.norm()));
  }
  return out;
}

}  // namespace mapserver::localization
