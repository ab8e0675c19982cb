// Road classifier (ch. 3.3.3): the committed model (models/road/road_boost.yml.gz, trained on
// kitti00-semantic-mini frames 0-1) on the held-out real frame 2; a quick retrain on one real frame;
// save / load round trip; errors.
#include <gtest/gtest.h>

#include <cmath>
#include <random>
#include <string>
#include <vector>

#include "server/core/localization/road_classifier.h"
#include "server/core/localization/road_training.h"
#include "tests/testdata/testdata.h"
#include "training/road/road_dataset.h"

namespace mapserver::localization {
namespace {

const std::string kModel = std::string(MAPSERVER_MODEL_DIR) + "/road/road_boost.yml.gz";

std::string MiniDir() { return testdata::DataPath("kitti00-semantic-mini"); }

std::vector<RoadLabel> AsLabels(const std::vector<uint8_t>& is_road) {
  std::vector<RoadLabel> out;
  for (const uint8_t v : is_road) out.push_back(v ? RoadLabel::kRoad : RoadLabel::kNonRoad);
  return out;
}

TEST(RoadClassifierTest, CommittedModelOnTheHeldOutRealFrame) {
  auto model = RoadClassifier::Load(kModel);
  ASSERT_TRUE(model.ok()) << model.status().ToString();
  EXPECT_EQ(model->grid_options().cell_size_m, 1.0);
  auto frame = LoadSemanticKittiRoadFrame(MiniDir(), 2);
  ASSERT_TRUE(frame.ok()) << frame.status().ToString();
  auto cells = LabelledCellsOfFrame(*frame, model->grid_options());
  ASSERT_TRUE(cells.ok());
  ASSERT_GT(cells->is_road.size(), 1000u);
  const RoadMetrics m = EvaluateRoad(model->PredictRoadProbability(cells->features), AsLabels(cells->is_road));
  // Measured (models/road/ROAD.md): accuracy 0.910, IoU road 0.802, IoU non-road 0.859, majority 0.596.
  EXPECT_GT(m.accuracy, 0.88) << m.ToString();
  EXPECT_GT(m.iou_road, 0.75) << m.ToString();
  EXPECT_GT(m.iou_non_road, 0.82) << m.ToString();
  EXPECT_GT(m.accuracy, m.majority_accuracy + 0.25) << m.ToString();

  // Classify() on the scan gives one cell per grid cell with enough points, with the same p_road.
  auto classified = model->Classify(frame->points_sensor, KittiTBaseVelodyne(), 12.5);
  ASSERT_TRUE(classified.ok());
  EXPECT_EQ(classified->timestamp_s, 12.5);
  EXPECT_EQ(classified->cell_size_m, 1.0);
  ASSERT_EQ(classified->cells.size(), cells->grid.cells.size());
  std::vector<float> rows;
  for (const RoadCellFeatures& c : cells->grid.cells) rows.insert(rows.end(), c.values.begin(), c.values.end());
  const std::vector<float> p = model->PredictRoadProbability(rows);
  size_t road = 0;
  for (size_t i = 0; i < p.size(); ++i) {
    EXPECT_EQ(classified->cells[i].p_road, p[i]);
    EXPECT_EQ(classified->cells[i].center_base, cells->grid.cells[i].center_base);
    EXPECT_LE(classified->cells[i].center_base.norm(), 40.0);
    road += classified->cells[i].is_road() ? 1 : 0;
  }
  // The car drives on a road: the cells under and just ahead of it are road.
  EXPECT_GT(road, p.size() / 4);
  size_t ahead = 0, ahead_road = 0;
  for (const RoadCell& c : classified->cells) {
    if (c.center_base.x() > 3 && c.center_base.x() < 10 && std::abs(c.center_base.y()) < 1.5) {
      ++ahead;
      ahead_road += c.is_road() ? 1 : 0;
    }
  }
  ASSERT_GT(ahead, 5u);
  EXPECT_GE(ahead_road, ahead * 9 / 10);
}

TEST(RoadClassifierTest, ShippedModelIsThePerSensorOneWhereOneWasTrainedForTheRows) {
  const std::string dir = std::string(MAPSERVER_MODEL_DIR) + "/road";
  EXPECT_EQ(RoadModelPathFor(dir, 64), kModel);
  EXPECT_EQ(RoadModelPathFor(dir, 32), kModel);
  EXPECT_EQ(RoadModelPathFor(dir, 16), dir + "/road_boost_16rows.yml.gz");
}

// The committed 16-row model on held-out frame 2 as a 16-beam sensor would see it (DERIVED:
// every 4th ring), against the 64-beam model on the same scan (models/road/ROAD.md).
TEST(RoadClassifierTest, SixteenRowModelOnTheDerivedHeldOutFrame) {
  auto model16 = RoadClassifier::Load(RoadModelPathFor(std::string(MAPSERVER_MODEL_DIR) + "/road", 16));
  auto model64 = RoadClassifier::Load(kModel);
  ASSERT_TRUE(model16.ok() && model64.ok());
  auto full = LoadSemanticKittiRoadFrame(MiniDir(), 2);
  ASSERT_TRUE(full.ok()) << full.status().ToString();
  auto frame = WithFewerBeams(*full, 16);
  ASSERT_TRUE(frame.ok()) << frame.status().ToString();
  EXPECT_LT(frame->points_sensor.size(), full->points_sensor.size() / 3);
  EXPECT_FALSE(WithFewerBeams(*full, 24).ok());
  const auto metrics = [&](const RoadClassifier& model) {
    auto cells = LabelledCellsOfFrame(*frame, model.grid_options());
    EXPECT_TRUE(cells.ok());
    return std::make_pair(EvaluateRoad(model.PredictRoadProbability(cells->features), AsLabels(cells->is_road)),
                          cells->is_road.size());
  };
  const auto [m16, cells16] = metrics(*model16);
  const auto [m64, cells64] = metrics(*model64);
  // Measured: 0.951 on 950 cells (>= 3 points) against 0.920 on 852 (>= 5 points).
  EXPECT_GT(m16.accuracy, 0.93) << m16.ToString();
  EXPECT_GT(m16.accuracy, m64.accuracy) << m16.ToString() << " / " << m64.ToString();
  EXPECT_GT(cells16, cells64);
}

TEST(RoadClassifierTest, QuickRetrainOnOneRealFrameBeatsTheMajority) {
  RoadGridOptions grid;
  auto f0 = LoadSemanticKittiRoadFrame(MiniDir(), 0);
  auto f2 = LoadSemanticKittiRoadFrame(MiniDir(), 2);
  ASSERT_TRUE(f0.ok() && f2.ok());
  auto train = LabelledCellsOfFrame(*f0, grid);
  auto test = LabelledCellsOfFrame(*f2, grid);
  ASSERT_TRUE(train.ok() && test.ok());
  RoadBoostOptions opt;
  opt.weak_count = 20;
  auto model = RoadClassifier::Train(train->features, train->is_road, grid, opt);
  ASSERT_TRUE(model.ok()) << model.status().ToString();
  const RoadMetrics m = EvaluateRoad(model->PredictRoadProbability(test->features), AsLabels(test->is_road));
  EXPECT_GT(m.accuracy, m.majority_accuracy + 0.2) << m.ToString();
  EXPECT_GT(m.accuracy, 0.85) << m.ToString();
}

TEST(RoadClassifierTest, SaveLoadRoundTripAndProbabilities) {
  // Synthetic rows: road rows are flat (std_z small), non-road rows tall (max height difference).
  std::mt19937 rng(9);
  std::uniform_real_distribution<float> u(0.f, 1.f);
  std::vector<float> rows;
  std::vector<uint8_t> y;
  for (int i = 0; i < 400; ++i) {
    const bool road = i % 2 == 0;
    for (int k = 0; k < kNumRoadFeatures; ++k) rows.push_back(u(rng));
    rows[rows.size() - 1] = road ? 0.05f * u(rng) : 0.5f + u(rng);  // max height difference
    y.push_back(road ? 1 : 0);
  }
  RoadGridOptions grid;
  grid.cell_size_m = 0.5;
  grid.max_range_m = 30.0;
  RoadBoostOptions opt;
  opt.weak_count = 10;
  opt.max_depth = 2;
  opt.min_samples_per_leaf = 5;
  auto model = RoadClassifier::Train(rows, y, grid, opt);
  ASSERT_TRUE(model.ok()) << model.status().ToString();
  const std::vector<float> p = model->PredictRoadProbability(rows);
  ASSERT_EQ(p.size(), y.size());
  for (size_t i = 0; i < p.size(); ++i) {
    ASSERT_GE(p[i], 0.f);
    ASSERT_LE(p[i], 1.f);
    EXPECT_EQ(p[i] >= 0.5f, y[i] == 1) << i;  // separable on one feature
  }
  testdata::TempDir dir;
  const std::string path = dir.File("m.yml.gz");
  ASSERT_TRUE(model->Save(path).ok());
  auto loaded = RoadClassifier::Load(path);
  ASSERT_TRUE(loaded.ok()) << loaded.status().ToString();
  EXPECT_EQ(loaded->grid_options().cell_size_m, 0.5);
  EXPECT_EQ(loaded->grid_options().max_range_m, 30.0);
  EXPECT_EQ(loaded->weak_count(), 10);
  EXPECT_EQ(loaded->PredictRoadProbability(rows), p);
  EXPECT_TRUE(loaded->PredictRoadProbability(std::vector<float>(5, 0.f)).empty());  // not a multiple of 9
}

TEST(RoadClassifierTest, ErrorsAreNamed) {
  const RoadGridOptions grid;
  std::vector<float> rows(2 * kNumRoadFeatures, 0.f);
  std::vector<uint8_t> same = {1, 1};
  auto one_class = RoadClassifier::Train(rows, same, grid, {});
  EXPECT_EQ(one_class.status().code(), StatusCode::kInvalidArgument);
  EXPECT_NE(one_class.status().message().find("both classes"), std::string::npos);
  std::vector<uint8_t> three = {1, 0, 1};
  EXPECT_NE(RoadClassifier::Train(rows, three, grid, {}).status().message().find("features"), std::string::npos);
  RoadBoostOptions bad;
  bad.weak_count = 0;
  std::vector<uint8_t> two = {1, 0};
  EXPECT_NE(RoadClassifier::Train(rows, two, grid, bad).status().message().find("weak_count"), std::string::npos);

  testdata::TempDir dir;
  EXPECT_EQ(RoadClassifier::Load(dir.File("missing.yml.gz")).status().code(), StatusCode::kNotFound);
  const std::string other = dir.File("other.yml");
  ASSERT_TRUE(testdata::WriteFile(other, "%YAML:1.0\n---\nsomething: 3\n").ok());
  auto not_ours = RoadClassifier::Load(other);
  EXPECT_EQ(not_ours.status().code(), StatusCode::kInvalidArgument);
  EXPECT_NE(not_ours.status().message().find("mapserver_road_classifier"), std::string::npos);
  const std::string garbage = dir.File("garbage.yml");
  ASSERT_TRUE(testdata::WriteFile(garbage, "\x01\x02 not yaml {{{").ok());
  EXPECT_FALSE(RoadClassifier::Load(garbage).ok());
}

}  // namespace
}  // namespace mapserver::localization
