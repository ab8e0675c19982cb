// Route planner (ch. 3.4) on real OpenStreetMap road graphs from the OSM import: the Karlsruhe
// extract of KITTI drive 2011_09_30_drive_0028 and Monaco (city scale). The imported graphs pass the
// planner's validation; A* equals Dijkstra on random start / goal pairs and expands fewer nodes;
// vehicles never drive a oneway backwards. Map data © OpenStreetMap contributors (ODbL).
#include <gtest/gtest.h>

#include <cstdio>
#include <memory>
#include <random>
#include <string>

#include "server/core/localization/geo_projection.h"
#include "server/core/localization/osm_import.h"
#include "server/core/planning/route_planner.h"
#include "tests/testdata/testdata.h"

namespace mapserver::planning {
namespace {

struct Case {
  const char* file;
  double lat_deg, lon_deg;  // map origin: the middle of the extract's header bounds
  int pairs;
};

void CheckRealNetwork(const Case& c) {
  auto projection = localization::GeoProjection::Create({c.lat_deg, c.lon_deg, 0.0});
  ASSERT_TRUE(projection.ok());
  auto network = localization::LoadOsmRoadNetwork(testdata::DataPath(std::string("osm/") + c.file), *projection);
  ASSERT_TRUE(network.ok()) << network.status().ToString();
  ASSERT_GT(network->graph.edges.size(), 100u);
  const auto graph = std::make_shared<const RoadGraph>(network->graph);
  auto planner = RoutePlanner::Create(graph);
  ASSERT_TRUE(planner.ok()) << planner.status().ToString();

  std::mt19937_64 rng(17);
  const Eigen::AlignedBox2d& box = network->bounds_map;
  std::uniform_real_distribution<double> ux(box.min().x(), box.max().x()), uy(box.min().y(), box.max().y());
  int found = 0;
  size_t expanded_astar = 0, expanded_dijkstra = 0;
  for (int i = 0; i < c.pairs; ++i) {
    const TravelMode mode = i % 2 == 0 ? TravelMode::kVehicle : TravelMode::kFoot;
    const Eigen::Vector2d start(ux(rng), uy(rng)), goal(ux(rng), uy(rng));
    const auto a = planner->Plan(start, goal, {mode});
    const auto d = planner->PlanDijkstra(start, goal, {mode});
    ASSERT_EQ(a.ok(), d.ok()) << a.status().ToString() << " / " << d.status().ToString();
    if (!a.ok()) {
      EXPECT_EQ(a.status().code(), StatusCode::kNotFound) << a.status().ToString();
      continue;
    }
    ++found;
    ASSERT_NEAR(a->road_length_m, d->road_length_m, 1e-6) << c.file << " pair " << i;
    EXPECT_GE(a->road_length_m + 1e-6, (a->goal_on_road.point_map - a->start_on_road.point_map).norm());
    EXPECT_NEAR(a->length_m, PolylineLength(a->polyline_map), 1e-6);
    expanded_astar += a->nodes_expanded;
    expanded_dijkstra += d->nodes_expanded;
    for (size_t k = 0; k < a->edge_indices.size(); ++k) {
      const RoadEdge& e = graph->edges[a->edge_indices[k]];
      EXPECT_NE(e.layers & (mode == TravelMode::kVehicle ? kVehicleLayer : kFootLayer), 0);
      if (mode == TravelMode::kVehicle && e.oneway_vehicle) {
        EXPECT_TRUE(a->edge_forward[k]);
      }
    }
  }
  std::printf("%s: %zu nodes, %zu edges; %d of %d random pairs routed; nodes expanded A* %zu, Dijkstra %zu\n", c.file,
              graph->nodes_map.size(), graph->edges.size(), found, c.pairs, expanded_astar, expanded_dijkstra);
  // Most random pairs are connected on a city network; A* searches less than Dijkstra.
  EXPECT_GT(found, c.pairs / 2) << c.file;
  EXPECT_LT(expanded_astar, expanded_dijkstra) << c.file;
}

TEST(RoutePlannerOsmTest, KarlsruheExtractAStarEqualsDijkstra) {
  CheckRealNetwork({"OSM_2011_09_30_drive_0028_small.xml", 48.9844125, 8.39869205, 200});
}

TEST(RoutePlannerOsmTest, MonacoAStarEqualsDijkstra) { CheckRealNetwork({"monaco.osm.pbf", 43.74, 7.42, 60}); }

}  // namespace
}  // namespace mapserver::planning
