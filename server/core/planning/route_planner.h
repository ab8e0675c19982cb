// Route planning on the road network (thesis ch. 3.4): start and goal are projected onto the
// closest point of a road segment of the travel mode's layer, the two edges they land on are split
// there (virtually, the graph is not copied) and an A* search with the straight-line heuristic
// (eq. 3.8) connects them; the route is the polyline start -> projected start -> roads ->
// projected goal -> goal in the map frame.
//
// Costs are arc lengths of the edge shapes (RoadEdge::shape_map), so that partial edges cost their
// share of the geometry and the straight-line heuristic is admissible and consistent;
// RoadEdge::length_m is not read.
// Vehicle mode: only kVehicleLayer edges, `oneway_vehicle` edges only from -> to.
// Foot mode: only kFootLayer edges, every edge both ways.
//
// Thread-safety: a RoutePlanner is immutable after Create(); Plan*/Project are const and may run
// concurrently (each call has its own search state).
#pragma once

#include <Eigen/Core>
#include <cstdint>
#include <limits>
#include <memory>
#include <vector>

#include "server/core/planning/road_graph.h"
#include "server/core/planning/segment_index.h"
#include "common/status.h"

namespace mapserver::planning {

enum class TravelMode { kVehicle, kFoot };
const char* TravelModeName(TravelMode mode);  // "vehicle", "foot"

struct RouteOptions {
  TravelMode mode = TravelMode::kVehicle;
  // Start or goal farther than this from every road of the mode's layer: OUT_OF_RANGE.
  double max_snap_distance_m = std::numeric_limits<double>::infinity();
};

struct Route {
  TravelMode mode = TravelMode::kVehicle;
  // start, projected start, the shape points along the roads, projected goal, goal (map frame,
  // x east, y north) [m]. Consecutive duplicates are removed (e.g. a start exactly on a road).
  std::vector<Eigen::Vector2d> polyline_map;
  double length_m = 0.0;       // of polyline_map, connectors included
  double road_length_m = 0.0;  // along the network only, projected start to projected goal
  RoadProjection start_on_road;
  RoadProjection goal_on_road;
  // The edges driven, in order, partial first / last edges included (an edge may repeat when the
  // route enters and leaves the same edge, e.g. start and goal on one edge against a oneway).
  std::vector<uint32_t> edge_indices;
  // Per entry of edge_indices: true when that edge is travelled from -> to.
  std::vector<bool> edge_forward;
  // The OSM ways of edge_indices with consecutive repeats merged.
  std::vector<int64_t> osm_way_ids;
  size_t nodes_expanded = 0;  // search effort (A* vs Dijkstra)
};

// Checks what the planner relies on; errors name the edge or node: INVALID_ARGUMENT when
// node_osm_ids is non-empty and not the size of nodes_map, a node or shape point is not finite,
// an edge's from/to is out of range, a shape has fewer than 2 points, or a shape's ends are more
// than 1 cm from its nodes.
Status ValidateRoadGraph(const RoadGraph& graph);

class RoutePlanner {
 public:
  // Validates `graph` (ValidateRoadGraph) and builds the per-mode adjacency and segment indices.
  // An empty graph is valid (every Plan then fails with NOT_FOUND). `index_cell_size_m` > 0.
  static StatusOr<RoutePlanner> Create(std::shared_ptr<const RoadGraph> graph, double index_cell_size_m = 25.0);

  // The closest point on a road of the mode's layer. NOT_FOUND when the layer has no edge;
  // INVALID_ARGUMENT for a non-finite point.
  StatusOr<RoadProjection> Project(const Eigen::Vector2d& point_map, TravelMode mode) const;

  // The shortest route by A* (straight-line heuristic). Errors: INVALID_ARGUMENT for a non-finite
  // start/goal or a bad max_snap_distance_m (named); OUT_OF_RANGE naming start or goal when it is
  // beyond max_snap_distance_m; NOT_FOUND when the mode's layer has no edge, or the projected goal cannot be reached from the
  // projected start (the message says so, and for vehicles that oneway restrictions apply).
  StatusOr<Route> Plan(const Eigen::Vector2d& start_map, const Eigen::Vector2d& goal_map,
                       const RouteOptions& options = {}) const;
  // The same search without heuristic (Dijkstra): the reference for A* in the tests.
  StatusOr<Route> PlanDijkstra(const Eigen::Vector2d& start_map, const Eigen::Vector2d& goal_map,
                               const RouteOptions& options = {}) const;

  const RoadGraph& graph() const { return *graph_; }

 private:
  struct Arc {
    uint32_t to;
    uint32_t edge;
    bool forward;
    double cost_m;
  };
  struct Layer {
    std::vector<uint32_t> arc_start;  // per node, into arcs (size nodes + 1)
    std::vector<Arc> arcs;
    std::unique_ptr<SegmentIndex> index;
  };
  RoutePlanner() = default;
  const Layer& LayerOf(TravelMode mode) const { return mode == TravelMode::kVehicle ? *vehicle_ : *foot_; }
  StatusOr<Route> Search(const Eigen::Vector2d& start_map, const Eigen::Vector2d& goal_map,
                         const RouteOptions& options, bool use_heuristic) const;

  std::shared_ptr<const RoadGraph> graph_;
  std::vector<std::vector<double>> edge_arc_m_;  // per edge, cumulative arc length per shape point
  std::shared_ptr<const Layer> vehicle_;
  std::shared_ptr<const Layer> foot_;
};

// Arc length of a polyline [m].
double PolylineLength(const std::vector<Eigen::Vector2d>& points);

}  // namespace mapserver::planning
