// Map-aware evidence (issue 19): what the map says at a scan's points, the batched cell read it
// goes through, the fusion with an estimator's probabilities, and the model file.
#include "server/core/mapping/map_evidence.h"

#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "tests/core/mapping/map_test_util.h"

namespace mapserver::mapping {
namespace {

using testing::MakeMap;
using testing::SmallConfig;

// A synthetic scan from the origin: a wall of hits at x = 5 m (y, z in [-1, 1]), each with
// probabilities p.
std::vector<PointXYZI> SyntheticWall(double x_m) {
  std::vector<PointXYZI> pts;
  for (int iy = -10; iy <= 10; ++iy) {
    for (int iz = -10; iz <= 10; ++iz) {
      pts.push_back({static_cast<float>(x_m), 0.1f * static_cast<float>(iy), 0.1f * static_cast<float>(iz), 0.5f});
    }
  }
  return pts;
}

void IntegrateWall(MultiClassMap& map, double x_m, const DynamicProbabilities& p, int times) {
  const std::vector<PointXYZI> wall = SyntheticWall(x_m);
  const std::vector<DynamicProbabilities> probs(wall.size(), p);
  for (int i = 0; i < times; ++i) {
    ScanInput in;
    in.points_sensor = wall;
    in.probabilities = probs;
    map.Integrate(in);
  }
}

TEST(MapEvidenceTest, FreeSpaceHitsAndUnknownCellsGiveTheirFeatures) {
  auto map = MakeMap(SmallConfig(0.1));
  ASSERT_NE(map, nullptr);
  IntegrateWall(*map, 5.0, DynamicProbabilities::Certain(DynamicType::kMovable), 4);
  // A point on the wall, one in the space the rays crossed, one beyond the wall, one off to the side.
  const std::vector<PointXYZI> probe = {{5.0f, 0.f, 0.f, 0.f}, {2.55f, 0.f, 0.f, 0.f}, {7.f, 0.f, 0.f, 0.f},
                                        {0.f, 5.f, 0.f, 0.f}};
  const std::vector<MapEvidence> e = ReadMapEvidence(*map, probe, Transform3d::Identity());
  ASSERT_EQ(e.size(), 4u);
  // Hit four times as movable: a rich cell whose type is movable.
  EXPECT_EQ(e[0][kKnown], 1.f);
  EXPECT_EQ(e[0][kFreeSeen], 0.f);
  EXPECT_GT(e[0][kRichMovable], 0.9f);
  EXPECT_LT(e[0][kRichStatic], 0.05f);
  EXPECT_NEAR(e[0][kRichHits], std::log1p(4.f), 1e-5f);
  // Seen through by 4 scans: free, no rich features.
  EXPECT_EQ(e[1][kKnown], 1.f);
  EXPECT_GT(e[1][kFreeSeen], std::log1p(3.f));
  EXPECT_EQ(e[1][kRichHits], 0.f);
  EXPECT_EQ(e[1][kRichMovable], 0.f);
  // Never observed: nothing at all.
  for (size_t i : {size_t{2}, size_t{3}}) {
    for (float v : e[i]) EXPECT_EQ(v, 0.f) << "point " << i;
  }
  // The pose is applied: the same wall point seen from a sensor 1 m behind the origin.
  Transform3d T = Transform3d::Identity();
  T.translation() = Eigen::Vector3d(-1.0, 0.0, 0.0);
  const std::vector<PointXYZI> shifted = {{6.0f, 0.f, 0.f, 0.f}};
  EXPECT_EQ(ReadMapEvidence(*map, shifted, T)[0], e[0]);
}

TEST(MapEvidenceTest, BatchedCellReadsEqualSingleReads) {
  auto map = MakeMap(SmallConfig(0.1));
  ASSERT_NE(map, nullptr);
  IntegrateWall(*map, 4.0, DynamicProbabilities::Certain(DynamicType::kStatic), 2);
  IntegrateWall(*map, 6.0, DynamicProbabilities::Normalized(0.2f, 0.3f, 0.5f), 1);
  std::mt19937 rng(7);
  std::uniform_int_distribution<int> coord(-70, 70);
  std::vector<CellIndex> cells;
  for (int i = 0; i < 5000; ++i) cells.push_back({coord(rng), coord(rng) / 5, coord(rng) / 5});
  cells.push_back({40, 0, 0});  // on the first wall
  std::vector<std::optional<CellEstimate>> batch(cells.size());
  map->ReadCells(cells, batch);
  size_t known = 0;
  for (size_t i = 0; i < cells.size(); ++i) {
    const std::optional<CellEstimate> one = map->ReadCell(cells[i]);
    ASSERT_EQ(batch[i].has_value(), one.has_value()) << i;
    if (!one) continue;
    ++known;
    EXPECT_EQ(EvidenceOfCell(batch[i]), EvidenceOfCell(one)) << i;
    EXPECT_EQ(batch[i]->hits, one->hits);
    EXPECT_EQ(batch[i]->misses, one->misses);
  }
  EXPECT_GT(known, 100u);  // the probe covers free and hit cells, not only unknown ones
}

TEST(MapEvidenceTest, FusionIsBayesInLogOddsAndLeavesUnknownCellsAlone) {
  const DynamicProbabilities p = DynamicProbabilities::Normalized(0.7f, 0.2f, 0.1f);
  MapEvidenceModel model;
  model.weights[1][kFreeSeen] = 2.f;   // free space seen before: moving more likely
  model.weights[0][kRichStatic] = -1.f;
  // Unknown cell: exactly the estimator's probabilities, whatever the weights.
  const DynamicProbabilities unknown = FuseMapEvidence(model, p, MapEvidence{});
  EXPECT_EQ(unknown.p_static, p.p_static);
  EXPECT_EQ(unknown.p_moving, p.p_moving);
  // Known free cell with log(1 + misses) = 1.5: p'(moving) / p'(static) = p(moving) / p(static) * e^3.
  MapEvidence free{};
  free[kKnown] = 1.f;
  free[kFreeSeen] = 1.5f;
  const DynamicProbabilities f = FuseMapEvidence(model, p, free);
  EXPECT_NEAR(f.p_moving / f.p_static, (0.1 / 0.7) * std::exp(3.0), 1e-4);
  EXPECT_NEAR(f.p_movable / f.p_static, 0.2 / 0.7, 1e-5);
  EXPECT_NEAR(f.p_static + f.p_movable + f.p_moving, 1.f, 1e-6f);
  // Zero weights: the estimator's probabilities (to rounding).
  const DynamicProbabilities z = FuseMapEvidence(MapEvidenceModel{}, p, free);
  EXPECT_NEAR(z.p_static, p.p_static, 1e-6f);
  EXPECT_NEAR(z.p_movable, p.p_movable, 1e-6f);
  // A certain estimate stays finite (log floored) and can still be moved by strong evidence.
  model.weights[1][kFreeSeen] = 20.f;
  const DynamicProbabilities c = FuseMapEvidence(model, DynamicProbabilities::Certain(DynamicType::kStatic), free);
  EXPECT_TRUE(c.IsValid());
  EXPECT_GT(c.p_moving, 0.99f);
}

TEST(MapEvidenceTest, ModelFileRoundTripsAndNamesTheBadField) {
  MapEvidenceModel m;
  for (size_t k = 0; k < 2; ++k) {
    for (size_t j = 0; j < kNumMapEvidenceFeatures; ++j) m.weights[k][j] = 0.25f * static_cast<float>(k + 1) - 0.1f * static_cast<float>(j);
  }
  const std::string text = MapEvidenceModelJson(m, R"({"fit_scans":[60,69]})");
  auto back = ParseMapEvidenceModel(text);
  ASSERT_TRUE(back.ok()) << back.status().ToString();
  EXPECT_EQ(back->weights, m.weights);
  EXPECT_NE(text.find("fit_scans"), std::string::npos);

  std::string missing = text;
  const size_t at = missing.find("\"free_seen\"", missing.find("\"moving\""));
  ASSERT_NE(at, std::string::npos);
  missing.replace(at, 11, "\"freeseen\"");
  auto bad = ParseMapEvidenceModel(missing);
  ASSERT_FALSE(bad.ok());
  EXPECT_EQ(bad.status().code(), StatusCode::kInvalidArgument);
  EXPECT_NE(bad.status().message().find("weights.moving.free_seen"), std::string::npos) << bad.status().ToString();
  EXPECT_FALSE(ParseMapEvidenceModel(R"({"format":"other"})").ok());
  EXPECT_FALSE(ParseMapEvidenceModel("not json").ok());
  EXPECT_EQ(LoadMapEvidenceModel("/nonexistent/map_evidence.json").status().code(), StatusCode::kNotFound);
}

}  // namespace
}  // namespace mapserver::mapping
