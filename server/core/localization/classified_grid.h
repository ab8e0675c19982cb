// A LiDAR scan reduced to road / non-road cells around the robot (thesis ch. 3.3.3): the input
// of the OSM sensor model. Produced by the road classifier (real scans) or by the simulation of
// `mapeval osm` (synthetic, ch. 3.5.4); consumed by the particle filter and its baselines.
// Thread-safety: plain value types.
#pragma once

#include <Eigen/Core>
#include <vector>

namespace mapserver::localization {

struct RoadCell {
  // Centre of the cell in the robot's base frame (x forward, y left) [m].
  Eigen::Vector2d center_base = Eigen::Vector2d::Zero();
  // Classifier output: probability that the cell is road.
  float p_road = 0.f;
  bool is_road() const { return p_road >= 0.5f; }
};

struct ClassifiedGrid {
  double cell_size_m = 1.0;
  double timestamp_s = 0.0;
  std::vector<RoadCell> cells;  // only cells that were observed (enough points); no order implied
};

}  // namespace mapserver::localization
