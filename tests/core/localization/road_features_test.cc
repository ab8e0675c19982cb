// Road cell features (ch. 3.3.3) on hand-made synthetic cells: a flat road-like plane and a wall
// behave as expected, the mount transform is applied, cells with too few points and points out of
// range are skipped; cell labels and metrics on hand-counted examples.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <random>
#include <vector>

#include "server/core/localization/road_classifier.h"
#include "server/core/localization/road_features.h"
#include "server/core/localization/road_training.h"

namespace mapserver::localization {
namespace {

enum Feature { kMeanZ, kStdZ, kMeanI2, kStdI, kPlaneRms, kNx, kNy, kNz, kMaxDz };

// Synthetic: n points uniformly in the cell [x0, x0 + 1) x [y0, y0 + 1), height z_fn(x, y, i).
template <typename Fn>
void AddPatch(std::vector<PointXYZI>* out, std::mt19937& rng, double x0, double y0, int n, Fn z_fn,
              float intensity) {
  std::uniform_real_distribution<double> u(0.02, 0.98);
  for (int i = 0; i < n; ++i) {
    const double x = x0 + u(rng), y = y0 + u(rng);
    out->push_back({static_cast<float>(x), static_cast<float>(y), static_cast<float>(z_fn(x, y, i)), intensity});
  }
}

const RoadCellFeatures* CellAt(const RoadFeatureGrid& grid, int ix, int iy) {
  for (const RoadCellFeatures& c : grid.cells) {
    if (c.index.x() == ix && c.index.y() == iy) return &c;
  }
  return nullptr;
}

TEST(RoadFeaturesTest, AFlatPlaneAndAWallAreToldApart) {
  std::mt19937 rng(3);
  std::normal_distribution<double> noise(0.0, 0.01);
  std::vector<PointXYZI> pts;
  // Synthetic road cell (5, 2): flat at z = 0 with 1 cm noise, intensity 0.3.
  AddPatch(&pts, rng, 5.0, 2.0, 200, [&](double, double, int) { return noise(rng); }, 0.3f);
  // Synthetic wall cell (-7, 4): a vertical plane x = -6.5, z uniform in [0, 2], intensity
  // alternating 0.1 / 0.5.
  std::uniform_real_distribution<double> uz(0.0, 2.0), uy(4.02, 4.98);
  for (int i = 0; i < 400; ++i) {
    pts.push_back({-6.5f, static_cast<float>(uy(rng)), static_cast<float>(uz(rng)), i % 2 == 0 ? 0.1f : 0.5f});
  }
  RoadGridOptions opt;
  auto grid = ComputeRoadFeatures(pts, Transform3d::Identity(), opt);
  ASSERT_TRUE(grid.ok()) << grid.status().ToString();
  ASSERT_EQ(grid->cells.size(), 2u);
  const RoadCellFeatures* road = CellAt(*grid, 5, 2);
  const RoadCellFeatures* wall = CellAt(*grid, -7, 4);
  ASSERT_NE(road, nullptr);
  ASSERT_NE(wall, nullptr);
  EXPECT_EQ(road->num_points, 200);
  EXPECT_NEAR(road->center_base.x(), 5.5, 1e-12);
  EXPECT_NEAR(road->center_base.y(), 2.5, 1e-12);

  const auto& r = road->values;
  EXPECT_NEAR(r[kMeanZ], 0.0, 0.005);
  EXPECT_NEAR(r[kStdZ], 0.01, 0.003);
  EXPECT_NEAR(r[kMeanI2], 0.09, 1e-5);
  EXPECT_NEAR(r[kStdI], 0.0, 1e-3);
  EXPECT_NEAR(r[kPlaneRms], 0.01, 0.003);  // the noise
  EXPECT_GT(r[kNz], 0.99f);                // normal up
  EXPECT_LT(std::abs(r[kNx]) + std::abs(r[kNy]), 0.05f);
  EXPECT_LT(r[kMaxDz], 0.1f);

  const auto& w = wall->values;
  EXPECT_NEAR(w[kMeanZ], 1.0, 0.1);
  EXPECT_NEAR(w[kStdZ], 2.0 / std::sqrt(12.0), 0.05);  // uniform over 2 m
  EXPECT_NEAR(w[kMeanI2], (0.01 + 0.25) / 2, 1e-5);
  EXPECT_NEAR(w[kStdI], 0.2, 1e-4);
  EXPECT_LT(w[kPlaneRms], 1e-4f);  // exactly planar
  EXPECT_GT(std::abs(w[kNx]), 0.99f);  // horizontal normal
  EXPECT_LT(w[kNz], 0.05f);
  EXPECT_GE(w[kNz], 0.0f);  // oriented up
  EXPECT_GT(w[kMaxDz], 1.9f);
  // Every point maps to its cell.
  ASSERT_EQ(grid->point_cell.size(), pts.size());
  for (size_t i = 0; i < pts.size(); ++i) {
    ASSERT_GE(grid->point_cell[i], 0);
    EXPECT_EQ(&grid->cells[static_cast<size_t>(grid->point_cell[i])], i < 200 ? road : wall);
  }
}

TEST(RoadFeaturesTest, HeightsAreInTheBaseFrame) {
  // Synthetic: flat ground 1.73 m below a KITTI-mounted Velodyne.
  std::mt19937 rng(4);
  std::vector<PointXYZI> pts;
  AddPatch(&pts, rng, 10.0, -3.0, 50, [](double, double, int) { return -1.73; }, 0.2f);
  auto in_sensor = ComputeRoadFeatures(pts, Transform3d::Identity(), {});
  auto in_base = ComputeRoadFeatures(pts, KittiTBaseVelodyne(), {});
  ASSERT_TRUE(in_sensor.ok() && in_base.ok());
  ASSERT_EQ(in_sensor->cells.size(), 1u);
  ASSERT_EQ(in_base->cells.size(), 1u);
  EXPECT_NEAR(in_sensor->cells[0].values[kMeanZ], -1.73, 1e-5);
  EXPECT_NEAR(in_base->cells[0].values[kMeanZ], 0.0, 1e-5);
  // A yawed mount moves the cell: rotate the sensor 90 degrees left.
  Transform3d T = KittiTBaseVelodyne();
  T.linear() = Eigen::AngleAxisd(M_PI / 2, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  auto yawed = ComputeRoadFeatures(pts, T, {});
  ASSERT_TRUE(yawed.ok());
  ASSERT_EQ(yawed->cells.size(), 1u);
  EXPECT_EQ(yawed->cells[0].index, Eigen::Vector2i(2, 10));  // x_base = -y_sensor in [2, 3), y_base = x_sensor in [10, 11)
}

TEST(RoadFeaturesTest, CellsWithTooFewPointsAndPointsOutOfRangeAreSkipped) {
  std::mt19937 rng(5);
  std::vector<PointXYZI> pts;
  const auto flat = [](double, double, int) { return 0.0; };
  AddPatch(&pts, rng, 3.0, 3.0, 4, flat, 0.1f);   // 4 points: too few with the default 5
  AddPatch(&pts, rng, 6.0, 3.0, 5, flat, 0.1f);   // exactly 5: kept
  AddPatch(&pts, rng, 45.0, 0.0, 20, flat, 0.1f); // beyond max_range_m 40
  AddPatch(&pts, rng, 0.0, 0.0, 20, flat, 0.1f);  // within min_range_m 2 of the robot
  pts.push_back({std::numeric_limits<float>::quiet_NaN(), 6.5f, 0.f, 0.1f});
  auto grid = ComputeRoadFeatures(pts, Transform3d::Identity(), {});
  ASSERT_TRUE(grid.ok());
  ASSERT_EQ(grid->cells.size(), 1u);
  EXPECT_EQ(grid->cells[0].index, Eigen::Vector2i(6, 3));
  EXPECT_EQ(grid->cells[0].num_points, 5);
  EXPECT_EQ(grid->skipped_cells, 1u);
  for (size_t i = 0; i < pts.size(); ++i) EXPECT_EQ(grid->point_cell[i], (i >= 4 && i < 9) ? 0 : -1) << i;
  // With min_points_per_cell 4 the first cell is kept too.
  RoadGridOptions four;
  four.min_points_per_cell = 4;
  auto g4 = ComputeRoadFeatures(pts, Transform3d::Identity(), four);
  ASSERT_TRUE(g4.ok());
  EXPECT_EQ(g4->cells.size(), 2u);
  EXPECT_EQ(g4->skipped_cells, 0u);
}

TEST(RoadFeaturesTest, BadOptionsAreNamed) {
  const std::vector<PointXYZI> pts;
  RoadGridOptions o;
  o.cell_size_m = 0.0;
  auto g = ComputeRoadFeatures(pts, Transform3d::Identity(), o);
  ASSERT_FALSE(g.ok());
  EXPECT_NE(g.status().message().find("cell_size_m"), std::string::npos);
  o = {};
  o.min_points_per_cell = 2;
  EXPECT_NE(ComputeRoadFeatures(pts, Transform3d::Identity(), o).status().message().find("min_points_per_cell"),
            std::string::npos);
  o = {};
  o.max_range_m = 1.0;  // below min_range_m 2
  EXPECT_NE(ComputeRoadFeatures(pts, Transform3d::Identity(), o).status().message().find("max_range_m"),
            std::string::npos);
  // An empty scan is valid: no cells.
  auto empty = ComputeRoadFeatures(pts, Transform3d::Identity(), {});
  ASSERT_TRUE(empty.ok());
  EXPECT_TRUE(empty->cells.empty());
}

TEST(RoadTrainingTest, SemanticKittiClassesAndCellLabels) {
  EXPECT_EQ(RoadLabelOfSemanticKittiClass(40), RoadLabel::kRoad);
  EXPECT_EQ(RoadLabelOfSemanticKittiClass(44), RoadLabel::kRoad);
  EXPECT_EQ(RoadLabelOfSemanticKittiClass(60), RoadLabel::kRoad);
  EXPECT_EQ(RoadLabelOfSemanticKittiClass(48), RoadLabel::kNonRoad);  // sidewalk
  EXPECT_EQ(RoadLabelOfSemanticKittiClass(72), RoadLabel::kNonRoad);  // terrain
  EXPECT_EQ(RoadLabelOfSemanticKittiClass(10), RoadLabel::kNonRoad);  // car
  EXPECT_EQ(RoadLabelOfSemanticKittiClass(0), RoadLabel::kIgnore);
  EXPECT_EQ(RoadLabelOfSemanticKittiClass(1), RoadLabel::kIgnore);

  // Synthetic grid of 3 cells and 9 points.
  RoadFeatureGrid grid;
  grid.cells.resize(3);
  grid.point_cell = {0, 0, 0, 1, 1, 1, 2, 2, -1};
  const RoadLabel R = RoadLabel::kRoad, N = RoadLabel::kNonRoad, I = RoadLabel::kIgnore;
  const std::vector<RoadLabel> pl = {R, R, N, N, N, R, I, R, R};
  auto labels = LabelCells(grid, pl, 2);
  EXPECT_EQ(labels, (std::vector<RoadLabel>{R, N, I}));  // cell 2 has only 1 labelled point
  labels = LabelCells(grid, pl, 1);
  EXPECT_EQ(labels[2], R);
  EXPECT_EQ(LabelCells(grid, std::vector<RoadLabel>(3, R), 1), (std::vector<RoadLabel>(3, I)));  // size mismatch

  const std::vector<float> p = {0.9f, 0.8f, 0.2f, 0.1f, 0.6f, 0.4f, 0.7f};
  const std::vector<RoadLabel> t = {R, N, N, N, N, R, I};
  const RoadMetrics m = EvaluateRoad(p, t);
  EXPECT_EQ(m.cells, 6u);
  EXPECT_EQ(m.true_road, 1u);
  EXPECT_EQ(m.false_road, 2u);
  EXPECT_EQ(m.true_non_road, 2u);
  EXPECT_EQ(m.false_non_road, 1u);
  EXPECT_NEAR(m.accuracy, 3.0 / 6, 1e-12);
  EXPECT_NEAR(m.iou_road, 1.0 / 4, 1e-12);
  EXPECT_NEAR(m.iou_non_road, 2.0 / 5, 1e-12);
  EXPECT_NEAR(m.majority_accuracy, 4.0 / 6, 1e-12);
  const std::vector<RoadMetrics> parts = {m, m};
  const RoadMetrics both = CombineRoadMetrics(parts);
  EXPECT_EQ(both.cells, 12u);
  EXPECT_NEAR(both.iou_road, 1.0 / 4, 1e-12);
}

}  // namespace
}  // namespace mapserver::localization
