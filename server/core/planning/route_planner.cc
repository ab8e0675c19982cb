#include "server/core/planning/route_planner.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <queue>
#include <string>
#include <utility>

namespace mapserver::planning {

namespace {

constexpr double kEndpointToleranceM = 0.01;
constexpr double kDuplicatePointM = 1e-6;

std::string Xy(const Eigen::Vector2d& p) {
  char buf[96];
  std::snprintf(buf, sizeof(buf), "(%.2f, %.2f)", p.x(), p.y());
  return buf;
}

uint8_t LayerBit(TravelMode mode) { return mode == TravelMode::kVehicle ? kVehicleLayer : kFootLayer; }

bool BackwardAllowed(const RoadEdge& edge, TravelMode mode) {
  return mode == TravelMode::kFoot || !edge.oneway_vehicle;
}

// The point at arc length `s` along an edge shape with cumulative arc lengths `arc`.
Eigen::Vector2d PointAt(const RoadEdge& edge, const std::vector<double>& arc, double s) {
  const auto it = std::upper_bound(arc.begin(), arc.end(), s);
  if (it == arc.begin()) return edge.shape_map.front();
  if (it == arc.end()) return edge.shape_map.back();
  const size_t i = static_cast<size_t>(it - arc.begin());  // arc[i - 1] <= s < arc[i]
  const double len = arc[i] - arc[i - 1];
  const double t = len > 0.0 ? (s - arc[i - 1]) / len : 0.0;
  return edge.shape_map[i - 1] + t * (edge.shape_map[i] - edge.shape_map[i - 1]);
}

void AppendPoint(std::vector<Eigen::Vector2d>* out, const Eigen::Vector2d& p) {
  if (out->empty() || (out->back() - p).norm() > kDuplicatePointM) out->push_back(p);
}

// The part of the shape between arc lengths s0 and s1 (either order) in travel order.
void AppendSubShape(const RoadEdge& edge, const std::vector<double>& arc, double s0, double s1,
                    std::vector<Eigen::Vector2d>* out) {
  AppendPoint(out, PointAt(edge, arc, s0));
  if (s0 <= s1) {
    for (size_t i = 0; i < arc.size(); ++i) {
      if (arc[i] > s0 && arc[i] < s1) AppendPoint(out, edge.shape_map[i]);
    }
  } else {
    for (size_t i = arc.size(); i-- > 0;) {
      if (arc[i] < s0 && arc[i] > s1) AppendPoint(out, edge.shape_map[i]);
    }
  }
  AppendPoint(out, PointAt(edge, arc, s1));
}

}  // namespace

const char* TravelModeName(TravelMode mode) { return mode == TravelMode::kVehicle ? "vehicle" : "foot"; }

double PolylineLength(const std::vector<Eigen::Vector2d>& points) {
  double length_m = 0.0;
  for (size_t i = 1; i < points.size(); ++i) length_m += (points[i] - points[i - 1]).norm();
  return length_m;
}

Status ValidateRoadGraph(const RoadGraph& graph) {
  const size_t n = graph.nodes_map.size();
  if (!graph.node_osm_ids.empty() && graph.node_osm_ids.size() != n) {
    return InvalidArgumentError("road graph: node_osm_ids has " + std::to_string(graph.node_osm_ids.size()) +
                                " entries for " + std::to_string(n) + " nodes");
  }
  for (size_t i = 0; i < n; ++i) {
    if (!graph.nodes_map[i].allFinite()) {
      return InvalidArgumentError("road graph: nodes_map[" + std::to_string(i) + "] is not finite");
    }
  }
  for (size_t e = 0; e < graph.edges.size(); ++e) {
    const RoadEdge& edge = graph.edges[e];
    const std::string where = "road graph: edges[" + std::to_string(e) + "] (way " + std::to_string(edge.osm_way_id) + ")";
    if (edge.from >= n || edge.to >= n) {
      return InvalidArgumentError(where + ": from/to " + std::to_string(edge.from) + "/" + std::to_string(edge.to) +
                                  " out of range for " + std::to_string(n) + " nodes");
    }
    if (edge.shape_map.size() < 2) {
      return InvalidArgumentError(where + ": shape_map has " + std::to_string(edge.shape_map.size()) +
                                  " points, at least 2 (the end nodes) are needed");
    }
    for (const Eigen::Vector2d& p : edge.shape_map) {
      if (!p.allFinite()) return InvalidArgumentError(where + ": shape_map has a non-finite point");
    }
    if ((edge.shape_map.front() - graph.nodes_map[edge.from]).norm() > kEndpointToleranceM ||
        (edge.shape_map.back() - graph.nodes_map[edge.to]).norm() > kEndpointToleranceM) {
      return InvalidArgumentError(where + ": shape_map does not start at node `from` " +
                                  Xy(graph.nodes_map[edge.from]) + " and end at node `to` " +
                                  Xy(graph.nodes_map[edge.to]));
    }
  }
  return Status::Ok();
}

StatusOr<RoutePlanner> RoutePlanner::Create(std::shared_ptr<const RoadGraph> graph, double index_cell_size_m) {
  if (graph == nullptr) return InvalidArgumentError("graph: null");
  if (!(index_cell_size_m > 0.0) || !std::isfinite(index_cell_size_m)) {
    return InvalidArgumentError("index_cell_size_m: must be a finite value > 0");
  }
  MAPSERVER_RETURN_IF_ERROR(ValidateRoadGraph(*graph));
  RoutePlanner planner;
  planner.graph_ = std::move(graph);
  const RoadGraph& g = *planner.graph_;
  planner.edge_arc_m_.resize(g.edges.size());
  for (size_t e = 0; e < g.edges.size(); ++e) {
    std::vector<double>& arc = planner.edge_arc_m_[e];
    const auto& shape = g.edges[e].shape_map;
    arc.resize(shape.size());
    arc[0] = 0.0;
    for (size_t i = 1; i < shape.size(); ++i) arc[i] = arc[i - 1] + (shape[i] - shape[i - 1]).norm();
  }
  for (const TravelMode mode : {TravelMode::kVehicle, TravelMode::kFoot}) {
    auto layer = std::make_shared<Layer>();
    const uint8_t bit = LayerBit(mode);
    const size_t n = g.nodes_map.size();
    std::vector<std::pair<uint32_t, Arc>> arcs;  // (from node, arc)
    for (uint32_t e = 0; e < g.edges.size(); ++e) {
      const RoadEdge& edge = g.edges[e];
      if ((edge.layers & bit) == 0) continue;
      const double len = planner.edge_arc_m_[e].back();
      arcs.push_back({edge.from, Arc{edge.to, e, true, len}});
      if (BackwardAllowed(edge, mode)) arcs.push_back({edge.to, Arc{edge.from, e, false, len}});
    }
    layer->arc_start.assign(n + 1, 0);
    for (const auto& [from, arc] : arcs) ++layer->arc_start[from + 1];
    for (size_t i = 0; i < n; ++i) layer->arc_start[i + 1] += layer->arc_start[i];
    layer->arcs.resize(arcs.size());
    std::vector<uint32_t> fill(layer->arc_start.begin(), layer->arc_start.end() - 1);
    for (const auto& [from, arc] : arcs) layer->arcs[fill[from]++] = arc;
    layer->index = std::make_unique<SegmentIndex>(g, bit, index_cell_size_m);
    (mode == TravelMode::kVehicle ? planner.vehicle_ : planner.foot_) = std::move(layer);
  }
  return planner;
}

StatusOr<RoadProjection> RoutePlanner::Project(const Eigen::Vector2d& point_map, TravelMode mode) const {
  if (!point_map.allFinite()) return InvalidArgumentError("point: not finite");
  const std::optional<RoadProjection> p = LayerOf(mode).index->Closest(point_map);
  if (!p) {
    return NotFoundError(std::string("road graph: no edge of the ") + TravelModeName(mode) + " layer (" +
                         std::to_string(graph_->edges.size()) + " edges in all)");
  }
  return *p;
}

StatusOr<Route> RoutePlanner::Plan(const Eigen::Vector2d& start_map, const Eigen::Vector2d& goal_map,
                                   const RouteOptions& options) const {
  return Search(start_map, goal_map, options, /*use_heuristic=*/true);
}

StatusOr<Route> RoutePlanner::PlanDijkstra(const Eigen::Vector2d& start_map, const Eigen::Vector2d& goal_map,
                                           const RouteOptions& options) const {
  return Search(start_map, goal_map, options, /*use_heuristic=*/false);
}

StatusOr<Route> RoutePlanner::Search(const Eigen::Vector2d& start_map, const Eigen::Vector2d& goal_map,
                                     const RouteOptions& options, bool use_heuristic) const {
  if (!start_map.allFinite()) return InvalidArgumentError("start: not finite");
  if (!goal_map.allFinite()) return InvalidArgumentError("goal: not finite");
  if (!(options.max_snap_distance_m >= 0.0)) return InvalidArgumentError("max_snap_distance_m: must be >= 0");
  const TravelMode mode = options.mode;
  const char* mode_name = TravelModeName(mode);
  StatusOr<RoadProjection> start_p = Project(start_map, mode);
  if (!start_p.ok()) return start_p.status();
  StatusOr<RoadProjection> goal_p = Project(goal_map, mode);
  if (!goal_p.ok()) return goal_p.status();
  if (start_p->distance_m > options.max_snap_distance_m) {
    return OutOfRangeError("start " + Xy(start_map) + ": the closest " + mode_name + " road is " +
                         std::to_string(start_p->distance_m) + " m away (max_snap_distance_m " +
                         std::to_string(options.max_snap_distance_m) + ")");
  }
  if (goal_p->distance_m > options.max_snap_distance_m) {
    return OutOfRangeError("goal " + Xy(goal_map) + ": the closest " + mode_name + " road is " +
                         std::to_string(goal_p->distance_m) + " m away (max_snap_distance_m " +
                         std::to_string(options.max_snap_distance_m) + ")");
  }

  const RoadGraph& g = *graph_;
  const Layer& layer = LayerOf(mode);
  const uint32_t n = static_cast<uint32_t>(g.nodes_map.size());
  const uint32_t kStart = n;
  const uint32_t kGoal = n + 1;
  const RoadEdge& es = g.edges[start_p->edge];
  const RoadEdge& eg = g.edges[goal_p->edge];
  const double s_start = start_p->offset_along_edge_m;
  const double s_goal = goal_p->offset_along_edge_m;
  const double len_goal = edge_arc_m_[goal_p->edge].back();
  const double len_start = edge_arc_m_[start_p->edge].back();
  // A projection onto an end node of a oneway edge is at that node: leaving towards it (start)
  // or arriving from it (goal) costs nothing and breaks no oneway rule.
  constexpr double kAtNodeM = 1e-9;
  const bool start_back = BackwardAllowed(es, mode) || s_start <= kAtNodeM;
  const bool goal_back = BackwardAllowed(eg, mode) || len_goal - s_goal <= kAtNodeM;

  const auto position = [&](uint32_t v) -> const Eigen::Vector2d& {
    return v == kStart ? start_p->point_map : (v == kGoal ? goal_p->point_map : g.nodes_map[v]);
  };
  const auto heuristic = [&](uint32_t v) {
    return use_heuristic ? (position(v) - goal_p->point_map).norm() : 0.0;
  };

  // How each node was reached: from `pred` along `edge` from arc length s_from to s_to.
  struct Pred {
    uint32_t pred = 0;
    uint32_t edge = 0;
    double s_from = 0.0;
    double s_to = 0.0;
  };
  std::vector<double> dist(n + 2, std::numeric_limits<double>::infinity());
  std::vector<Pred> pred(n + 2);
  std::vector<uint8_t> closed(n + 2, 0);
  using Entry = std::pair<double, uint32_t>;  // (f = g + h, node)
  std::priority_queue<Entry, std::vector<Entry>, std::greater<>> open;
  const auto relax = [&](uint32_t from, uint32_t to, double cost, uint32_t edge, double s_from, double s_to) {
    const double d = dist[from] + cost;
    if (closed[to] || d >= dist[to]) return;
    dist[to] = d;
    pred[to] = {from, edge, s_from, s_to};
    open.push({d + heuristic(to), to});
  };

  Route route;
  route.mode = mode;
  dist[kStart] = 0.0;
  open.push({heuristic(kStart), kStart});
  while (!open.empty()) {
    const auto [f, u] = open.top();
    open.pop();
    if (closed[u]) continue;
    closed[u] = 1;
    ++route.nodes_expanded;
    if (u == kGoal) break;
    if (u == kStart) {
      relax(u, es.to, len_start - s_start, start_p->edge, s_start, len_start);
      if (start_back) relax(u, es.from, s_start, start_p->edge, s_start, 0.0);
      if (start_p->edge == goal_p->edge) {
        if (s_goal >= s_start) relax(u, kGoal, s_goal - s_start, start_p->edge, s_start, s_goal);
        if (start_back && s_goal <= s_start) relax(u, kGoal, s_start - s_goal, start_p->edge, s_start, s_goal);
      }
      continue;
    }
    for (uint32_t k = layer.arc_start[u]; k < layer.arc_start[u + 1]; ++k) {
      const Arc& arc = layer.arcs[k];
      const double len = edge_arc_m_[arc.edge].back();
      relax(u, arc.to, arc.cost_m, arc.edge, arc.forward ? 0.0 : len, arc.forward ? len : 0.0);
    }
    if (u == eg.from) relax(u, kGoal, s_goal, goal_p->edge, 0.0, s_goal);
    if (goal_back && u == eg.to) relax(u, kGoal, len_goal - s_goal, goal_p->edge, len_goal, s_goal);
  }
  if (!closed[kGoal]) {
    std::string msg = std::string("no ") + mode_name + " route from " + Xy(start_map) + " (on edge " +
                      std::to_string(start_p->edge) + ", way " + std::to_string(es.osm_way_id) + ") to " +
                      Xy(goal_map) + " (on edge " + std::to_string(goal_p->edge) + ", way " +
                      std::to_string(eg.osm_way_id) + "): the roads are not connected in the " + mode_name + " layer";
    if (mode == TravelMode::kVehicle) msg += " (oneway restrictions respected)";
    return NotFoundError(msg);
  }

  // Walk back from the goal, then emit in travel order.
  std::vector<Pred> legs;
  for (uint32_t v = kGoal; v != kStart; v = pred[v].pred) legs.push_back(pred[v]);
  std::reverse(legs.begin(), legs.end());
  route.start_on_road = *start_p;
  route.goal_on_road = *goal_p;
  route.road_length_m = dist[kGoal];
  AppendPoint(&route.polyline_map, start_map);
  AppendPoint(&route.polyline_map, start_p->point_map);
  for (const Pred& leg : legs) {
    AppendSubShape(g.edges[leg.edge], edge_arc_m_[leg.edge], leg.s_from, leg.s_to, &route.polyline_map);
    route.edge_indices.push_back(leg.edge);
    route.edge_forward.push_back(leg.s_to >= leg.s_from - kAtNodeM);  // zero-length legs count as forward
    const int64_t way = g.edges[leg.edge].osm_way_id;
    if (route.osm_way_ids.empty() || route.osm_way_ids.back() != way) route.osm_way_ids.push_back(way);
  }
  AppendPoint(&route.polyline_map, goal_p->point_map);
  AppendPoint(&route.polyline_map, goal_map);
  route.length_m = PolylineLength(route.polyline_map);
  return route;
}

}  // namespace mapserver::planning
