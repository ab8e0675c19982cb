#include "common/dynamic_probabilities.h"

#include <gtest/gtest.h>

#include <limits>

namespace mapserver {
namespace {

TEST(DynamicProbabilitiesTest, NormalizedSumsToOne) {
  const auto p = DynamicProbabilities::Normalized(2.f, 1.f, 1.f);
  EXPECT_FLOAT_EQ(p.p_static, 0.5f);
  EXPECT_FLOAT_EQ(p.p_movable, 0.25f);
  EXPECT_FLOAT_EQ(p.p_moving, 0.25f);
  EXPECT_TRUE(p.IsValid());
  EXPECT_EQ(p.MostLikely(), DynamicType::kStatic);
}

TEST(DynamicProbabilitiesTest, DegenerateWeightsGiveUniform) {
  const float nan = std::numeric_limits<float>::quiet_NaN();
  for (const auto& p : {DynamicProbabilities::Normalized(0, 0, 0),
                        DynamicProbabilities::Normalized(nan, 1, 1),
                        DynamicProbabilities::Normalized(-1, 1, 1)}) {
    EXPECT_NEAR(p.p_static, 1.f / 3.f, 1e-6);
    EXPECT_TRUE(p.IsValid());
  }
}

TEST(DynamicProbabilitiesTest, MostLikelyAndCertain) {
  EXPECT_EQ(DynamicProbabilities::Certain(DynamicType::kMoving).MostLikely(), DynamicType::kMoving);
  EXPECT_EQ(DynamicProbabilities::Certain(DynamicType::kMovable).MostLikely(), DynamicType::kMovable);
  EXPECT_EQ((DynamicProbabilities{0.2f, 0.5f, 0.3f}).MostLikely(), DynamicType::kMovable);
  EXPECT_EQ(DynamicProbabilities::Certain(DynamicType::kMovable)[DynamicType::kMovable], 1.f);
  EXPECT_EQ(DynamicTypeName(DynamicType::kMovable), "movable");
}

TEST(DynamicProbabilitiesTest, InvalidWhenNotSummingToOne) {
  EXPECT_FALSE((DynamicProbabilities{0.5f, 0.5f, 0.5f}).IsValid());
  EXPECT_FALSE((DynamicProbabilities{1.5f, -0.5f, 0.f}).IsValid());
}

}  // namespace
}  // namespace mapserver
