#include "tests/eval/dynamics_eval.h"

#include <gtest/gtest.h>

#include <filesystem>

#include "tests/testdata/testdata.h"

namespace mapserver::eval {
namespace {

using T = DynamicType;

TEST(DynamicsScoreTest, IouAndConfusionOfTheArgmaxFollowEquation2_11) {
  DynamicsScore score(/*two_class=*/false);
  const std::vector<DynamicProbabilities> est{
      DynamicProbabilities::Certain(T::kStatic), DynamicProbabilities::Certain(T::kStatic),
      DynamicProbabilities::Certain(T::kMovable), DynamicProbabilities::Certain(T::kMoving),
      DynamicProbabilities::Certain(T::kMovable)};
  const std::vector<T> truth{T::kStatic, T::kMovable, T::kMovable, T::kMoving, T::kStatic};
  const std::vector<uint8_t> labelled{1, 1, 1, 1, 0};  // the last point is not scored
  score.Add(est, truth, labelled);
  EXPECT_EQ(score.points(), 4u);
  EXPECT_EQ(score.confusion()[1][0], 1u);  // a movable point called static
  const std::vector<double> iou = score.Iou();
  ASSERT_EQ(iou.size(), 3u);
  EXPECT_DOUBLE_EQ(iou[0], 1.0 / 2.0);  // TP 1, FN 0, FP 1
  EXPECT_DOUBLE_EQ(iou[1], 1.0 / 2.0);  // TP 1, FN 1, FP 0
  EXPECT_DOUBLE_EQ(iou[2], 1.0);
}

TEST(DynamicsScoreTest, PrCurveAndEqualErrorPointOnKnownScores) {
  DynamicsScore score(/*two_class=*/true);
  // Scores 0.9 and 0.7 on two dynamic points, 0.8 and 0.1 on two static ones.
  const std::vector<DynamicProbabilities> est{{0.1f, 0.9f, 0.f}, {0.3f, 0.7f, 0.f}, {0.2f, 0.8f, 0.f}, {0.9f, 0.1f, 0.f}};
  const std::vector<T> truth{T::kMovable, T::kMoving, T::kStatic, T::kStatic};
  score.Add(est, truth, std::vector<uint8_t>(4, 1));
  const auto curve = score.PrCurve();
  // At threshold 0.85: 1 TP, 0 FP. At 0.75: 1 TP 1 FP. At 0.65: 2 TP 1 FP. At 0.05: 2 TP 2 FP.
  const auto at = [&](double thr) {
    for (const auto& p : curve) {
      if (p.threshold <= thr) return p;
    }
    return curve.back();
  };
  EXPECT_DOUBLE_EQ(at(0.85).precision, 1.0);
  EXPECT_DOUBLE_EQ(at(0.85).recall, 0.5);
  EXPECT_DOUBLE_EQ(at(0.75).precision, 0.5);
  EXPECT_DOUBLE_EQ(at(0.65).recall, 1.0);
  EXPECT_NEAR(at(0.65).precision, 2.0 / 3.0, 1e-12);
  const auto eer = score.EqualErrorPoint();
  ASSERT_TRUE(eer.has_value());
  EXPECT_NEAR(eer->precision, eer->recall, 1e-9);
  EXPECT_GT(score.AveragePrecision(), 0.5);
  EXPECT_LE(score.AveragePrecision(), 1.0);
}

TEST(DynamicsScoreTest, AllStaticHasNoEqualErrorPoint) {
  DynamicsScore score(/*two_class=*/true);
  const std::vector<DynamicProbabilities> est(4, DynamicProbabilities::Certain(T::kStatic));
  const std::vector<T> truth{T::kMovable, T::kStatic, T::kStatic, T::kStatic};
  score.Add(est, truth, std::vector<uint8_t>(4, 1));
  EXPECT_FALSE(score.EqualErrorPoint().has_value());
}

TEST(DynamicsScoreTest, WritesAPrCurvePng) {
  DynamicsScore score(true);
  const std::vector<DynamicProbabilities> est{{0.1f, 0.9f, 0.f}, {0.9f, 0.1f, 0.f}};
  score.Add(est, std::vector<T>{T::kMovable, T::kStatic}, std::vector<uint8_t>(2, 1));
  const testdata::TempDir dir;
  const std::string path = dir.File("pr.png");
  ASSERT_TRUE(WritePrCurvePng(path, "test", {{"a", score.PrCurve()}}).ok());
  EXPECT_GT(std::filesystem::file_size(path), 1000u);
  EXPECT_FALSE(WritePrCurvePng(dir.File("missing/dir/pr.png"), "test", {}).ok());
}

}  // namespace
}  // namespace mapserver::eval
