// Closest point on the road network (thesis ch. 3.4: start and goal are projected onto the
// closest point of a street segment): a uniform grid over the segments of the edge shapes of one
// travel layer, searched ring by ring outwards from the query cell.
// Thread-safety: immutable after construction; Closest() is const and may run concurrently.
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <optional>
#include <vector>

#include "server/core/planning/road_graph.h"

namespace mapserver::planning {

// Where a query point lands on the network.
struct RoadProjection {
  uint32_t edge = 0;     // index into RoadGraph::edges
  uint32_t segment = 0;  // shape segment [segment, segment + 1] of that edge
  double t = 0.0;        // position on that segment in [0, 1]
  Eigen::Vector2d point_map = Eigen::Vector2d::Zero();  // the closest point [m]
  double distance_m = 0.0;                              // from the query to point_map
  double offset_along_edge_m = 0.0;                     // arc length from the edge's `from` node [m]
};

class SegmentIndex {
 public:
  // Indexes every shape segment of the edges whose `layers` share a bit with `layer_mask`.
  // `graph` must outlive the index and must have passed ValidateRoadGraph (shapes of >= 2 points).
  // `cell_size_m` > 0 is the grid resolution.
  SegmentIndex(const RoadGraph& graph, uint8_t layer_mask, double cell_size_m);

  // The closest point on an indexed segment to `query_map` (ties: the lowest edge index, then
  // segment); nullopt when nothing is indexed. Exact: the ring search stops only when no
  // unvisited cell can hold a closer segment.
  std::optional<RoadProjection> Closest(const Eigen::Vector2d& query_map) const;

  size_t num_segments() const { return segments_.size(); }

 private:
  struct Segment {
    uint32_t edge;
    uint32_t index;
    double offset_m;  // arc length of the edge's shape before this segment
  };
  int64_t CellIndex(int cx, int cy) const { return static_cast<int64_t>(cy) * nx_ + cx; }

  const RoadGraph* graph_;
  double cell_size_m_;
  Eigen::Vector2d origin_map_ = Eigen::Vector2d::Zero();  // lower-left corner of cell (0, 0)
  int nx_ = 0;
  int ny_ = 0;
  std::vector<Segment> segments_;
  // Compressed rows: the segments of cell c are cell_items_[cell_start_[c] .. cell_start_[c + 1]).
  std::vector<uint32_t> cell_start_;
  std::vector<uint32_t> cell_items_;
};

// Closest point on the segment a-b to p: the parameter t in [0, 1] (0 for a degenerate segment).
double ClosestParameterOnSegment(const Eigen::Vector2d& a, const Eigen::Vector2d& b, const Eigen::Vector2d& p);

}  // namespace mapserver::planning
