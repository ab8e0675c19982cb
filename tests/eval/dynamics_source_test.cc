#include "tests/eval/dynamics_source.h"

#include <gtest/gtest.h>

#include <array>

namespace mapserver::eval {
namespace {

std::vector<DynamicType> Truth(size_t n) {
  std::vector<DynamicType> t(n);
  for (size_t i = 0; i < n; ++i) t[i] = static_cast<DynamicType>(i % 3);
  return t;
}

TEST(DynamicsSourceTest, NoisyLabelsHaveTheAskedAccuracyAndSpreadConfusions) {
  NoisyLabelOptions o;
  o.accuracy = 0.8;
  auto source = std::move(*MakeDynamicsSource(kNoisyLabelsName, o));
  EXPECT_EQ(source->Description(), "synthetic-noisy-labels (label-derived, not an estimator)");
  const auto truth = Truth(30000);
  const std::vector<PointXYZI> points(truth.size());
  const auto p = source->Estimate(points, truth, 7);
  ASSERT_EQ(p.size(), truth.size());
  std::array<std::array<size_t, 3>, 3> confusion{};
  for (size_t i = 0; i < p.size(); ++i) {
    ASSERT_TRUE(p[i].IsValid()) << i;
    ++confusion[static_cast<size_t>(truth[i])][static_cast<size_t>(p[i].MostLikely())];
  }
  for (size_t l = 0; l < 3; ++l) {
    EXPECT_NEAR(confusion[l][l] / 10000.0, 0.8, 0.015) << l;
    // Both other types get about half of the confusions.
    EXPECT_NEAR(confusion[l][(l + 1) % 3] / 10000.0, 0.1, 0.015) << l;
    EXPECT_NEAR(confusion[l][(l + 2) % 3] / 10000.0, 0.1, 0.015) << l;
  }
}

TEST(DynamicsSourceTest, NoisyLabelsAreSeededPerScan) {
  auto source = std::move(*MakeDynamicsSource(kNoisyLabelsName, {}));
  const auto truth = Truth(100);
  const std::vector<PointXYZI> points(truth.size());
  const auto a = source->Estimate(points, truth, 1);
  const auto b = source->Estimate(points, truth, 1);
  const auto c = source->Estimate(points, truth, 2);
  size_t same_ab = 0, same_ac = 0;
  for (size_t i = 0; i < a.size(); ++i) {
    same_ab += a[i].p_static == b[i].p_static && a[i].p_moving == b[i].p_moving;
    same_ac += a[i].p_static == c[i].p_static;
  }
  EXPECT_EQ(same_ab, a.size());
  EXPECT_LT(same_ac, 5u);
}

TEST(DynamicsSourceTest, AccuracyOneIsAlwaysRightAndOracleIsCertain) {
  NoisyLabelOptions o;
  o.accuracy = 1.0;
  auto noisy = std::move(*MakeDynamicsSource(kNoisyLabelsName, o));
  auto oracle = std::move(*MakeDynamicsSource(kOracleLabelsName, o));
  const auto truth = Truth(3000);
  const std::vector<PointXYZI> points(truth.size());
  const auto p = noisy->Estimate(points, truth, 3);
  const auto q = oracle->Estimate(points, truth, 3);
  for (size_t i = 0; i < truth.size(); ++i) {
    EXPECT_EQ(p[i].MostLikely(), truth[i]);
    EXPECT_LT(p[i][truth[i]], 1.f);  // noisy, not certain
    EXPECT_EQ(q[i][truth[i]], 1.f);
  }
}

TEST(DynamicsSourceTest, RejectsUnknownNamesAndBadOptions) {
  EXPECT_EQ(MakeDynamicsSource("network", {}).status().code(), StatusCode::kInvalidArgument);
  NoisyLabelOptions bad;
  bad.accuracy = 1.5;
  auto s = MakeDynamicsSource(kNoisyLabelsName, bad);
  ASSERT_FALSE(s.ok());
  EXPECT_NE(s.status().message().find("accuracy"), std::string::npos);
  bad = {};
  bad.concentration_other = 0.0;
  EXPECT_FALSE(MakeDynamicsSource(kNoisyLabelsName, bad).ok());
}

}  // namespace
}  // namespace mapserver::eval
