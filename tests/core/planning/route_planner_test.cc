// Route planner (thesis ch. 3.4) on hand-made and random geometric road graphs (all synthetic):
// projection onto segments against brute force, A* against Dijkstra and against an independent
// reference search on a graph where the start and goal edges are split for real, oneway, layers,
// and the errors.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <memory>
#include <random>
#include <vector>

#include "server/core/planning/road_graph.h"
#include "server/core/planning/route_planner.h"
#include "server/core/planning/segment_index.h"

namespace mapserver::planning {
namespace {

using Eigen::Vector2d;
constexpr uint8_t kBoth = kVehicleLayer | kFootLayer;

// Adds an edge whose shape is `via` between the two nodes.
void AddEdge(RoadGraph* g, uint32_t from, uint32_t to, uint8_t layers, bool oneway, int64_t way,
             std::vector<Vector2d> via = {}) {
  RoadEdge e;
  e.from = from;
  e.to = to;
  e.layers = layers;
  e.oneway_vehicle = oneway;
  e.osm_way_id = way;
  e.shape_map.push_back(g->nodes_map[from]);
  for (const Vector2d& p : via) e.shape_map.push_back(p);
  e.shape_map.push_back(g->nodes_map[to]);
  e.length_m = PolylineLength(e.shape_map);
  g->edges.push_back(std::move(e));
}

RoadGraph Nodes(std::vector<Vector2d> nodes) {
  RoadGraph g;
  g.nodes_map = std::move(nodes);
  for (size_t i = 0; i < g.nodes_map.size(); ++i) g.node_osm_ids.push_back(static_cast<int64_t>(1000 + i));
  return g;
}

RoutePlanner MakePlanner(RoadGraph g, double cell_m = 25.0) {
  auto planner = RoutePlanner::Create(std::make_shared<const RoadGraph>(std::move(g)), cell_m);
  EXPECT_TRUE(planner.ok()) << planner.status().ToString();
  return std::move(planner).value();
}

// Synthetic random geometric graph in [0, size]^2: each node joined to 1..3 nearest neighbours,
// some edges curved, some oneway, layers mixed. May be disconnected.
RoadGraph RandomGraph(std::mt19937_64& rng, int n, double size_m, double oneway_share) {
  std::uniform_real_distribution<double> coord(0.0, size_m);
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  std::vector<Vector2d> nodes;
  for (int i = 0; i < n; ++i) nodes.emplace_back(coord(rng), coord(rng));
  RoadGraph g = Nodes(nodes);
  int64_t way = 1;
  for (int i = 0; i < n; ++i) {
    std::vector<std::pair<double, int>> by_dist;
    for (int j = 0; j < n; ++j) {
      if (j != i) by_dist.push_back({(nodes[static_cast<size_t>(j)] - nodes[static_cast<size_t>(i)]).norm(), j});
    }
    std::sort(by_dist.begin(), by_dist.end());
    const int k = 1 + static_cast<int>(unit(rng) * 3.0);
    for (int m = 0; m < k && m < static_cast<int>(by_dist.size()); ++m) {
      const int j = by_dist[static_cast<size_t>(m)].second;
      const double r = unit(rng);
      const uint8_t layers = r < 0.7 ? kBoth : static_cast<uint8_t>(r < 0.85 ? kVehicleLayer : kFootLayer);
      std::vector<Vector2d> via;
      const int bends = static_cast<int>(unit(rng) * 3.0);
      const Vector2d a = nodes[static_cast<size_t>(i)], b = nodes[static_cast<size_t>(j)];
      const Vector2d normal = Vector2d(-(b - a).y(), (b - a).x()) * 0.2;
      for (int q = 1; q <= bends; ++q) {
        const double t = static_cast<double>(q) / (bends + 1);
        via.push_back(a + t * (b - a) + (unit(rng) - 0.5) * normal);
      }
      AddEdge(&g, static_cast<uint32_t>(i), static_cast<uint32_t>(j), layers, unit(rng) < oneway_share, way++, via);
    }
  }
  return g;
}

// Reference: a plain Dijkstra on explicit arcs, where the start and goal edges are really split
// at the projections (new nodes), independent of the planner's virtual split.
double ReferenceDistance(const RoadGraph& g, TravelMode mode, const RoadProjection& ps, const RoadProjection& pg) {
  const uint8_t bit = mode == TravelMode::kVehicle ? kVehicleLayer : kFootLayer;
  const size_t n = g.nodes_map.size();
  const size_t kS = n, kG = n + 1;
  struct A {
    size_t u, v;
    double w;
  };
  std::vector<A> arcs;
  for (uint32_t e = 0; e < g.edges.size(); ++e) {
    const RoadEdge& edge = g.edges[e];
    if ((edge.layers & bit) == 0) continue;
    const bool back = mode == TravelMode::kFoot || !edge.oneway_vehicle;
    // Points on this edge: its ends and the projections on it, by arc length.
    std::vector<std::pair<double, size_t>> pts = {{0.0, edge.from}, {PolylineLength(edge.shape_map), edge.to}};
    if (ps.edge == e) pts.push_back({ps.offset_along_edge_m, kS});
    if (pg.edge == e) pts.push_back({pg.offset_along_edge_m, kG});
    std::stable_sort(pts.begin(), pts.end(), [](const auto& x, const auto& y) { return x.first < y.first; });
    for (size_t i = 0; i + 1 < pts.size(); ++i) {
      const double w = pts[i + 1].first - pts[i].first;
      arcs.push_back({pts[i].second, pts[i + 1].second, w});
      // Points at the same arc length are the same place: zero-length moves both ways.
      if (back || w == 0.0) arcs.push_back({pts[i + 1].second, pts[i].second, w});
    }
  }
  std::vector<double> d(n + 2, std::numeric_limits<double>::infinity());
  std::vector<bool> done(n + 2, false);
  d[kS] = 0.0;
  for (;;) {
    size_t best = n + 2;
    for (size_t v = 0; v < n + 2; ++v) {
      if (!done[v] && std::isfinite(d[v]) && (best == n + 2 || d[v] < d[best])) best = v;
    }
    if (best == n + 2) break;
    done[best] = true;
    for (const A& a : arcs) {
      if (a.u == best) d[a.v] = std::min(d[a.v], d[best] + a.w);
    }
  }
  return d[kG];
}

TEST(SegmentIndexTest, ProjectsOntoTheClosestPointOfASegment) {
  RoadGraph g = Nodes({{0, 0}, {10, 10}});
  AddEdge(&g, 0, 1, kBoth, false, 7, {{10, 0}});  // (0,0) -> (10,0) -> (10,10)
  SegmentIndex index(g, kVehicleLayer, 4.0);
  ASSERT_EQ(index.num_segments(), 2u);
  auto p = index.Closest({5, 3});
  ASSERT_TRUE(p.has_value());
  EXPECT_EQ(p->segment, 0u);
  EXPECT_NEAR(p->point_map.x(), 5.0, 1e-12);
  EXPECT_NEAR(p->point_map.y(), 0.0, 1e-12);
  EXPECT_NEAR(p->distance_m, 3.0, 1e-12);
  EXPECT_NEAR(p->offset_along_edge_m, 5.0, 1e-12);
  EXPECT_NEAR(p->t, 0.5, 1e-12);
  p = index.Closest({13, 4});  // beside the second segment
  ASSERT_TRUE(p.has_value());
  EXPECT_EQ(p->segment, 1u);
  EXPECT_NEAR(p->point_map.x(), 10.0, 1e-12);
  EXPECT_NEAR(p->point_map.y(), 4.0, 1e-12);
  EXPECT_NEAR(p->offset_along_edge_m, 14.0, 1e-12);
  p = index.Closest({-3, -4});  // beyond the first end: the end itself
  ASSERT_TRUE(p.has_value());
  EXPECT_NEAR(p->distance_m, 5.0, 1e-12);
  EXPECT_NEAR(p->t, 0.0, 1e-12);
  EXPECT_NEAR(p->offset_along_edge_m, 0.0, 1e-12);
  p = index.Closest({5000, -9000});  // far outside the grid
  ASSERT_TRUE(p.has_value());
  EXPECT_NEAR(p->distance_m, (Vector2d(5000, -9000) - Vector2d(10, 0)).norm(), 1e-9);
  // A layer without edges indexes nothing.
  SegmentIndex none(g, 0, 4.0);
  EXPECT_FALSE(none.Closest({0, 0}).has_value());
}

TEST(SegmentIndexTest, EqualsBruteForceOnRandomGraphs) {
  std::mt19937_64 rng(11);
  std::uniform_real_distribution<double> q(-300.0, 1300.0);
  for (int trial = 0; trial < 20; ++trial) {
    const RoadGraph g = RandomGraph(rng, 60, 1000.0, 0.0);
    for (const double cell_m : {0.5, 7.0, 60.0, 5000.0}) {
      SegmentIndex index(g, kVehicleLayer, cell_m);
      for (int k = 0; k < 50; ++k) {
        const Vector2d query(q(rng), q(rng));
        double best = std::numeric_limits<double>::infinity();
        for (const RoadEdge& e : g.edges) {
          if ((e.layers & kVehicleLayer) == 0) continue;
          for (size_t s = 0; s + 1 < e.shape_map.size(); ++s) {
            const double t = ClosestParameterOnSegment(e.shape_map[s], e.shape_map[s + 1], query);
            best = std::min(best, (e.shape_map[s] + t * (e.shape_map[s + 1] - e.shape_map[s]) - query).norm());
          }
        }
        const auto p = index.Closest(query);
        ASSERT_TRUE(p.has_value());
        ASSERT_NEAR(p->distance_m, best, 1e-9) << "trial " << trial << " cell " << cell_m;
        ASSERT_NEAR((p->point_map - query).norm(), p->distance_m, 1e-9);
        // The offset is the arc length to the point along the edge's shape.
        const RoadEdge& e = g.edges[p->edge];
        ASSERT_NE(e.layers & kVehicleLayer, 0);
        std::vector<Vector2d> head(e.shape_map.begin(), e.shape_map.begin() + p->segment + 1);
        head.push_back(p->point_map);
        ASSERT_NEAR(p->offset_along_edge_m, PolylineLength(head), 1e-9);
      }
    }
  }
}

TEST(RoutePlannerTest, AStarEqualsDijkstraAndASplitReferenceOnRandomGraphs) {
  std::mt19937_64 rng(5);
  std::uniform_real_distribution<double> q(-100.0, 1100.0);
  int routes = 0, unreachable = 0;
  size_t expanded_astar = 0, expanded_dijkstra = 0;
  for (int trial = 0; trial < 150; ++trial) {
    const int n = 10 + trial % 70;
    const RoadGraph graph = RandomGraph(rng, n, 1000.0, trial % 3 == 0 ? 0.0 : 0.25);
    const RoutePlanner planner = MakePlanner(graph, trial % 2 == 0 ? 25.0 : 3.0);
    for (const TravelMode mode : {TravelMode::kVehicle, TravelMode::kFoot}) {
      for (int k = 0; k < 6; ++k) {
        const Vector2d start(q(rng), q(rng)), goal(q(rng), q(rng));
        const RouteOptions opt{mode};
        const auto a = planner.Plan(start, goal, opt);
        const auto d = planner.PlanDijkstra(start, goal, opt);
        const auto ps = planner.Project(start, mode);
        const auto pg = planner.Project(goal, mode);
        ASSERT_TRUE(ps.ok() && pg.ok());
        const double ref = ReferenceDistance(graph, mode, *ps, *pg);
        ASSERT_EQ(a.ok(), d.ok()) << a.status().ToString() << " / " << d.status().ToString();
        ASSERT_EQ(a.ok(), std::isfinite(ref)) << "trial " << trial << " " << a.status().ToString();
        if (!a.ok()) {
          EXPECT_EQ(a.status().code(), StatusCode::kNotFound);
          EXPECT_NE(a.status().message().find("not connected"), std::string::npos) << a.status().message();
          ++unreachable;
          continue;
        }
        ++routes;
        ASSERT_NEAR(a->road_length_m, d->road_length_m, 1e-6) << "trial " << trial;
        ASSERT_NEAR(a->road_length_m, ref, 1e-6) << "trial " << trial;
        expanded_astar += a->nodes_expanded;
        expanded_dijkstra += d->nodes_expanded;
        // The polyline runs start -> roads -> goal and its length is the road length plus the
        // two connectors.
        ASSERT_GE(a->polyline_map.size(), 1u);
        EXPECT_NEAR((a->polyline_map.front() - start).norm(), 0.0, 1e-9);
        EXPECT_NEAR((a->polyline_map.back() - goal).norm(), 0.0, 1e-9);
        EXPECT_NEAR(a->length_m, PolylineLength(a->polyline_map), 1e-9);
        EXPECT_NEAR(a->length_m, a->road_length_m + ps->distance_m + pg->distance_m, 1e-6);
        ASSERT_EQ(a->edge_indices.size(), a->edge_forward.size());
        ASSERT_FALSE(a->edge_indices.empty());
        EXPECT_EQ(a->edge_indices.front(), ps->edge);
        EXPECT_EQ(a->edge_indices.back(), pg->edge);
        for (size_t i = 0; i < a->edge_indices.size(); ++i) {
          const RoadEdge& e = graph.edges[a->edge_indices[i]];
          EXPECT_NE(e.layers & (mode == TravelMode::kVehicle ? kVehicleLayer : kFootLayer), 0);
          if (mode == TravelMode::kVehicle && e.oneway_vehicle) {
            EXPECT_TRUE(a->edge_forward[i]) << "oneway edge " << a->edge_indices[i] << " driven backwards";
          }
        }
      }
    }
  }
  // Enough of both outcomes to mean something, and the heuristic saves work.
  EXPECT_GT(routes, 800);
  EXPECT_GT(unreachable, 20);
  EXPECT_LT(expanded_astar, expanded_dijkstra);
}

// Synthetic: a square block. The short way from S to G is the oneway edge 1 -> 0 (wrong way
// for S at node 0 to G at node 1); vehicles must drive around 0 -> 3 -> 2 -> 1.
RoadGraph OnewayBlock() {
  RoadGraph g = Nodes({{0, 0}, {100, 0}, {100, 100}, {0, 100}});
  AddEdge(&g, 1, 0, kBoth, /*oneway=*/true, 10);
  AddEdge(&g, 0, 3, kBoth, false, 11);
  AddEdge(&g, 3, 2, kBoth, false, 12);
  AddEdge(&g, 2, 1, kBoth, false, 13);
  return g;
}

TEST(RoutePlannerTest, VehiclesRespectOnewayPedestriansDoNot) {
  const RoutePlanner planner = MakePlanner(OnewayBlock());
  const Vector2d start(10, -5), goal(90, -5);  // both beside the oneway edge
  const auto car = planner.Plan(start, goal, {TravelMode::kVehicle});
  ASSERT_TRUE(car.ok()) << car.status().ToString();
  EXPECT_NEAR(car->road_length_m, 10 + 300 + 10, 1e-9);  // to node 0, around the block, from node 1
  EXPECT_EQ(car->osm_way_ids, (std::vector<int64_t>{10, 11, 12, 13, 10}));
  EXPECT_EQ(car->edge_forward, (std::vector<bool>{true, true, true, true, true}));
  EXPECT_NEAR(car->length_m, 320 + 10, 1e-9);
  const auto walk = planner.Plan(start, goal, {TravelMode::kFoot});
  ASSERT_TRUE(walk.ok()) << walk.status().ToString();
  EXPECT_NEAR(walk->road_length_m, 80, 1e-9);
  EXPECT_EQ(walk->osm_way_ids, (std::vector<int64_t>{10}));
  ASSERT_EQ(walk->polyline_map.size(), 4u);
  EXPECT_NEAR((walk->polyline_map[1] - Vector2d(10, 0)).norm(), 0.0, 1e-9);
  EXPECT_NEAR((walk->polyline_map[2] - Vector2d(90, 0)).norm(), 0.0, 1e-9);
  // Along the oneway (from 90 to 10) the car goes straight.
  const auto with = planner.Plan(goal, start, {TravelMode::kVehicle});
  ASSERT_TRUE(with.ok());
  EXPECT_NEAR(with->road_length_m, 80, 1e-9);
}

TEST(RoutePlannerTest, AOnewayDeadEndIsUnreachableForVehicles) {
  RoadGraph g = Nodes({{0, 0}, {100, 0}, {200, 0}});
  AddEdge(&g, 0, 1, kBoth, false, 1);
  AddEdge(&g, 2, 1, kBoth, /*oneway=*/true, 2);  // only from 2 towards 1
  const RoutePlanner planner = MakePlanner(g);
  const auto car = planner.Plan({10, 3}, {190, 3}, {TravelMode::kVehicle});
  ASSERT_FALSE(car.ok());
  EXPECT_EQ(car.status().code(), StatusCode::kNotFound);
  EXPECT_NE(car.status().message().find("oneway"), std::string::npos) << car.status().message();
  const auto back = planner.Plan({190, 3}, {10, 3}, {TravelMode::kVehicle});
  ASSERT_TRUE(back.ok()) << back.status().ToString();
  EXPECT_NEAR(back->road_length_m, 180, 1e-9);
  const auto walk = planner.Plan({10, 3}, {190, 3}, {TravelMode::kFoot});
  ASSERT_TRUE(walk.ok());
  EXPECT_NEAR(walk->road_length_m, 180, 1e-9);
}

TEST(RoutePlannerTest, AStartOnTheTailNodeOfAOnewayMayLeaveByOtherRoads) {
  // The start lies beside node 0, equally close to the oneway 0 -> 1 and the road 0 -> 2; the tie
  // goes to the oneway (edge 0, offset 0). Being at node 0 it may still take the road to 2.
  RoadGraph g = Nodes({{0, 0}, {100, 0}, {0, 100}});
  AddEdge(&g, 0, 1, kBoth, /*oneway=*/true, 1);
  AddEdge(&g, 0, 2, kBoth, false, 2);
  const RoutePlanner planner = MakePlanner(g);
  const auto r = planner.Plan({-5, -5}, {-3, 90}, {TravelMode::kVehicle});
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  EXPECT_EQ(r->start_on_road.edge, 0u);
  EXPECT_NEAR(r->start_on_road.offset_along_edge_m, 0.0, 1e-12);
  EXPECT_NEAR(r->road_length_m, 90, 1e-9);
  EXPECT_EQ(r->osm_way_ids, (std::vector<int64_t>{1, 2}));
  // Likewise a goal at the head node 1 of the oneway (tie with road 2 -> 1, the oneway wins) is
  // reached by road 2 -> 1, not only along the oneway.
  AddEdge(&g, 2, 1, kBoth, false, 3);
  const RoutePlanner planner2 = MakePlanner(g);
  const auto back = planner2.Plan({-3, 90}, {105, -5}, {TravelMode::kVehicle});
  ASSERT_TRUE(back.ok()) << back.status().ToString();
  EXPECT_EQ(back->goal_on_road.edge, 0u);
  EXPECT_NEAR(back->road_length_m, 10 + 100 * std::sqrt(2.0), 1e-9);
  EXPECT_EQ(back->osm_way_ids, (std::vector<int64_t>{2, 3, 1}));
}

TEST(RoutePlannerTest, LayersChooseTheEdges) {
  // A footway shortcut (0 -> 2 straight) and a vehicle road around (0 -> 1 -> 2).
  RoadGraph g = Nodes({{0, 0}, {50, 50}, {100, 0}});
  AddEdge(&g, 0, 2, kFootLayer, false, 1);
  AddEdge(&g, 0, 1, kVehicleLayer, false, 2);
  AddEdge(&g, 1, 2, kVehicleLayer, false, 3);
  const RoutePlanner planner = MakePlanner(g);
  const auto car = planner.Plan({0, -1}, {100, -1}, {TravelMode::kVehicle});
  ASSERT_TRUE(car.ok());
  EXPECT_NEAR(car->road_length_m, 2 * std::sqrt(2.0) * 50, 1e-9);
  EXPECT_EQ(car->osm_way_ids, (std::vector<int64_t>{2, 3}));
  // The car's start snaps to the closest *vehicle* road (node 0), not to the footway below it.
  EXPECT_NE(car->start_on_road.edge, 0u);
  const auto walk = planner.Plan({0, -1}, {100, -1}, {TravelMode::kFoot});
  ASSERT_TRUE(walk.ok());
  EXPECT_NEAR(walk->road_length_m, 100, 1e-9);
  EXPECT_EQ(walk->osm_way_ids, (std::vector<int64_t>{1}));
}

TEST(RoutePlannerTest, StartAndGoalOnOneCurvedEdge) {
  RoadGraph g = Nodes({{0, 0}, {20, 20}});
  AddEdge(&g, 0, 1, kBoth, false, 5, {{20, 0}});
  const RoutePlanner planner = MakePlanner(g);
  const auto r = planner.Plan({15, 1}, {19, 12}, {TravelMode::kVehicle});
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  EXPECT_NEAR(r->road_length_m, 5 + 12, 1e-9);  // (15,0) -> (20,0) -> (20,12)
  ASSERT_EQ(r->polyline_map.size(), 5u);
  EXPECT_NEAR((r->polyline_map[2] - Vector2d(20, 0)).norm(), 0.0, 1e-9);  // through the bend
  EXPECT_EQ(r->edge_indices, (std::vector<uint32_t>{0}));
  // Backwards along the same edge.
  const auto b = planner.Plan({19, 12}, {15, 1}, {TravelMode::kVehicle});
  ASSERT_TRUE(b.ok());
  EXPECT_NEAR(b->road_length_m, 17, 1e-9);
  EXPECT_EQ(b->edge_forward, (std::vector<bool>{false}));
}

TEST(RoutePlannerTest, ErrorsSayWhy) {
  // Disconnected: two separate roads.
  RoadGraph g = Nodes({{0, 0}, {10, 0}, {100, 0}, {110, 0}});
  AddEdge(&g, 0, 1, kBoth, false, 1);
  AddEdge(&g, 2, 3, kBoth, false, 2);
  const RoutePlanner planner = MakePlanner(g);
  const auto r = planner.Plan({5, 1}, {105, 1}, {TravelMode::kFoot});
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.status().code(), StatusCode::kNotFound);
  EXPECT_NE(r.status().message().find("not connected"), std::string::npos) << r.status().message();
  EXPECT_FALSE(planner.PlanDijkstra({5, 1}, {105, 1}, {TravelMode::kFoot}).ok());

  // Empty graph, and a graph without the mode's layer.
  const RoutePlanner empty = MakePlanner(RoadGraph{});
  const auto e = empty.Plan({0, 0}, {1, 1});
  ASSERT_FALSE(e.ok());
  EXPECT_EQ(e.status().code(), StatusCode::kNotFound);
  EXPECT_NE(e.status().message().find("no edge"), std::string::npos) << e.status().message();
  RoadGraph foot_only = Nodes({{0, 0}, {10, 0}});
  AddEdge(&foot_only, 0, 1, kFootLayer, false, 1);
  const RoutePlanner fp = MakePlanner(foot_only);
  EXPECT_EQ(fp.Plan({0, 0}, {10, 0}, {TravelMode::kVehicle}).status().code(), StatusCode::kNotFound);
  EXPECT_TRUE(fp.Plan({0, 0}, {10, 0}, {TravelMode::kFoot}).ok());

  // Bad input.
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const auto bad_start = planner.Plan({nan, 0}, {1, 0});
  EXPECT_EQ(bad_start.status().code(), StatusCode::kInvalidArgument);
  EXPECT_NE(bad_start.status().message().find("start"), std::string::npos);
  const auto bad_goal = planner.Plan({0, 0}, {0, std::numeric_limits<double>::infinity()});
  EXPECT_EQ(bad_goal.status().code(), StatusCode::kInvalidArgument);
  EXPECT_NE(bad_goal.status().message().find("goal"), std::string::npos);
  // Too far from any road.
  RouteOptions near;
  near.max_snap_distance_m = 20.0;
  const auto far = planner.Plan({5, 50}, {6, 1}, near);
  EXPECT_EQ(far.status().code(), StatusCode::kOutOfRange);
  EXPECT_NE(far.status().message().find("max_snap_distance_m"), std::string::npos);
  EXPECT_EQ(far.status().message().rfind("start", 0), 0u) << far.status().message();
  EXPECT_TRUE(planner.Plan({5, 15}, {6, 1}, near).ok());

  // Invalid graphs are refused at Create, naming the edge.
  RoadGraph bad = g;
  bad.edges[1].to = 9;
  auto c = RoutePlanner::Create(std::make_shared<const RoadGraph>(bad));
  ASSERT_FALSE(c.ok());
  EXPECT_EQ(c.status().code(), StatusCode::kInvalidArgument);
  EXPECT_NE(c.status().message().find("edges[1]"), std::string::npos) << c.status().message();
  bad = g;
  bad.edges[0].shape_map = {{0, 0}};
  EXPECT_EQ(RoutePlanner::Create(std::make_shared<const RoadGraph>(bad)).status().code(),
            StatusCode::kInvalidArgument);
  bad = g;
  bad.edges[0].shape_map.front() = {3, 3};  // does not start at its node
  EXPECT_EQ(RoutePlanner::Create(std::make_shared<const RoadGraph>(bad)).status().code(),
            StatusCode::kInvalidArgument);
  EXPECT_EQ(RoutePlanner::Create(nullptr).status().code(), StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace mapserver::planning
