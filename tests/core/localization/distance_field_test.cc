// DistanceField against brute-force distances to the polylines on a small map.
#include "server/core/localization/distance_field.h"

#include <gtest/gtest.h>

#include <cmath>
#include <optional>
#include <random>

#include "tests/testdata/testdata.h"

namespace mapserver::localization {
namespace {

std::vector<std::vector<Eigen::Vector2d>> SmallMap() {
  return {{{0.0, 0.0}, {40.0, 0.0}, {60.0, 25.0}},  // a bent road
          {{20.0, -30.0}, {20.0, 30.0}},            // a crossing road
          {{-10.0, 40.0}, {30.3, 47.7}},            // an oblique road off the others
          {{55.5, -20.2}}};                         // a single point
}

TEST(DistanceFieldTest, MatchesBruteForceOnASmallMap) {
  const auto roads = SmallMap();
  for (double res : {0.5, 0.25}) {
    DistanceFieldOptions o;
    o.resolution_m = res;
    o.margin_m = 15.0;
    StatusOr<DistanceField> f = DistanceField::BuildFromPolylines(roads, o);
    ASSERT_TRUE(f.ok()) << f.status().ToString();
    EXPECT_EQ(f->width(), static_cast<int>(std::ceil((70.0 + 30.0) / res)));
    double max_err = 0.0;
    for (int iy = 0; iy < f->height(); iy += 3) {
      for (int ix = 0; ix < f->width(); ix += 3) {
        const Eigen::Vector2d c = f->origin_map() + res * Eigen::Vector2d(ix + 0.5, iy + 0.5);
        const double brute = DistanceToPolylinesM(c, roads);
        const double got = f->data()[static_cast<size_t>(iy) * static_cast<size_t>(f->width()) + static_cast<size_t>(ix)];
        EXPECT_NEAR(f->NearestM(c), got, 1e-6);
        max_err = std::max(max_err, std::abs(got - brute));
      }
    }
    // Roads are drawn as lines of cells (see distance_field.h): within 0.8 cell.
    EXPECT_LE(max_err, res * 0.8) << res;
    EXPECT_GT(max_err, 0.0);
    std::mt19937 rng(3);
    std::uniform_real_distribution<double> ux(-10.0, 60.0), uy(-30.0, 47.0);
    for (int k = 0; k < 2000; ++k) {
      const Eigen::Vector2d p(ux(rng), uy(rng));
      const double brute = DistanceToPolylinesM(p, roads);
      EXPECT_NEAR(f->BilinearM(p), brute, res * 1.05) << p.transpose();
      EXPECT_NEAR(f->NearestM(p), brute, res * 1.42) << p.transpose();
    }
    // The extent: the roads' bounds (x −10…60, y −30…47.7) and the margin, on whole cells.
    const Eigen::AlignedBox2d extent = f->ExtentMap();
    EXPECT_NEAR(extent.min().x(), -25.0, 1e-9);
    EXPECT_NEAR(extent.min().y(), -45.0, 1e-9);
    EXPECT_NEAR(extent.max().x(), -25.0 + res * f->width(), 1e-9);
    EXPECT_GE(extent.max().y(), 47.7 + 15.0);
    EXPECT_LT(extent.max().y(), 47.7 + 15.0 + res);
    // Outside the raster: the largest distance of the raster.
    EXPECT_FALSE(f->Contains({500.0, 500.0}));
    EXPECT_EQ(f->NearestM({500.0, 500.0}), f->outside_distance_m());
    EXPECT_GT(f->outside_distance_m(), 14.0);
  }
}

TEST(DistanceFieldTest, BuildsFromTheGraphLayersOnly) {
  planning::RoadGraph g;
  g.nodes_map = {{0, 0}, {10, 0}, {0, 10}};
  g.node_osm_ids = {1, 2, 3};
  planning::RoadEdge road;
  road.from = 0;
  road.to = 1;
  road.layers = planning::kVehicleLayer | planning::kFootLayer;
  road.shape_map = {{0, 0}, {10, 0}};
  planning::RoadEdge footway;
  footway.from = 0;
  footway.to = 2;
  footway.layers = planning::kFootLayer;
  footway.shape_map = {{0, 0}, {0, 10}};
  g.edges = {road, footway};
  DistanceFieldOptions o;
  o.margin_m = 5.0;
  o.bounds_map = Eigen::AlignedBox2d(Eigen::Vector2d(0, 0), Eigen::Vector2d(10, 10));
  o.layers = planning::kVehicleLayer;
  StatusOr<DistanceField> veh = DistanceField::Build(g, o);
  ASSERT_TRUE(veh.ok());
  o.layers = planning::kVehicleLayer | planning::kFootLayer;
  StatusOr<DistanceField> all = DistanceField::Build(g, o);
  ASSERT_TRUE(all.ok());
  // (0, 8) lies on the footway: far from vehicle roads, on a road for pedestrians.
  EXPECT_NEAR(veh->BilinearM({0.0, 8.0}), 8.0, 0.5);
  EXPECT_NEAR(all->BilinearM({0.0, 8.0}), 0.0, 0.5);
  EXPECT_NEAR(veh->BilinearM({5.0, 3.0}), 3.0, 0.5);
}

TEST(DistanceFieldTest, RoadHeadingIsTheClosestRoadsDirection) {
  DistanceFieldOptions o;
  o.margin_m = 15.0;
  StatusOr<DistanceField> f = DistanceField::BuildFromPolylines(SmallMap(), o);
  ASSERT_TRUE(f.ok());
  const double kPi = 3.14159265358979323846;
  // Modulo π: a road runs both ways.
  auto near_heading = [&](const Eigen::Vector2d& p, double expected_rad) {
    const std::optional<double> h = f->RoadHeadingRad(p);
    ASSERT_TRUE(h.has_value()) << p.transpose();
    EXPECT_GE(*h, 0.0);
    EXPECT_LE(*h, kPi);
    const double d = std::remainder(*h - expected_rad, kPi);
    EXPECT_LT(std::abs(d), 0.03) << p.transpose() << " got " << *h << " expected " << expected_rad;
  };
  near_heading({8.0, 4.0}, 0.0);                 // beside the bent road's first piece, east
  near_heading({8.0, -9.0}, 0.0);                // farther off it, still closest to it
  near_heading({23.0, -20.0}, kPi / 2);          // beside the crossing road, north
  near_heading({17.0, 22.0}, kPi / 2);
  near_heading({52.0, 16.0}, std::atan2(25.0, 20.0));  // the bent road's second piece
  near_heading({10.0, 46.0}, std::atan2(7.7, 40.3));   // the oblique road, from beside it
  near_heading({10.0, 40.0}, std::atan2(7.7, 40.3));
  EXPECT_FALSE(f->RoadHeadingRad({500.0, 500.0}).has_value());  // outside the raster
}

TEST(DistanceFieldTest, SaveLoadRoundTripAndErrors) {
  DistanceFieldOptions o;
  o.margin_m = 5.0;
  StatusOr<DistanceField> f = DistanceField::BuildFromPolylines(SmallMap(), o);
  ASSERT_TRUE(f.ok());
  testdata::TempDir dir;
  ASSERT_TRUE(f->Save(dir.File("f.msdf")).ok());
  StatusOr<DistanceField> g = DistanceField::Load(dir.File("f.msdf"));
  ASSERT_TRUE(g.ok()) << g.status().ToString();
  ASSERT_EQ(g->width(), f->width());
  ASSERT_EQ(g->height(), f->height());
  EXPECT_EQ(g->origin_map(), f->origin_map());
  EXPECT_EQ(g->outside_distance_m(), f->outside_distance_m());
  for (size_t i = 0; i < static_cast<size_t>(f->width() * f->height()); ++i) ASSERT_EQ(g->data()[i], f->data()[i]);
  for (const Eigen::Vector2d& p : {Eigen::Vector2d(10.0, 3.0), Eigen::Vector2d(22.0, -20.0), Eigen::Vector2d(0.0, 45.0)}) {
    ASSERT_TRUE(f->RoadHeadingRad(p).has_value());
    EXPECT_EQ(g->RoadHeadingRad(p), f->RoadHeadingRad(p)) << p.transpose();
  }
  ASSERT_TRUE(testdata::WriteTruncatedCopy(dir.File("f.msdf"), dir.File("t.msdf"), 1000).ok());
  EXPECT_EQ(DistanceField::Load(dir.File("t.msdf")).status().code(), StatusCode::kDataLoss);
  EXPECT_EQ(DistanceField::Load(dir.File("none")).status().code(), StatusCode::kNotFound);

  o.resolution_m = 0.0;
  EXPECT_EQ(DistanceField::BuildFromPolylines(SmallMap(), o).status().code(), StatusCode::kInvalidArgument);
  o.resolution_m = 0.5;
  o.max_cells = 1000;
  EXPECT_EQ(DistanceField::BuildFromPolylines(SmallMap(), o).status().code(), StatusCode::kResourceExhausted);
  o.max_cells = 200'000'000;
  EXPECT_EQ(DistanceField::BuildFromPolylines({}, o).status().code(), StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace mapserver::localization
