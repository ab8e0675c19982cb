#include "common/packed_probabilities.h"

#include <gtest/gtest.h>

#include <limits>
#include <string>

namespace mapserver {
namespace {

TEST(PackedProbabilitiesTest, RoundTripsWithinHalfAStepAndSumsToOne) {
  const DynamicProbabilitiesPerPoint in = {
      DynamicProbabilities::Certain(DynamicType::kStatic),
      DynamicProbabilities::Certain(DynamicType::kMovable),
      DynamicProbabilities::Certain(DynamicType::kMoving),
      DynamicProbabilities::Normalized(0.5f, 0.3f, 0.2f),
      DynamicProbabilities::Normalized(1.f, 1.f, 1.f),  // 85 + 85 after rounding: both round down
      DynamicProbabilities{0.499f, 0.499f, 0.002f},     // 127 + 127
      DynamicProbabilities{0.502f, 0.498f, 0.f},        // 128 + 127: exactly 255
  };
  const std::string bytes = PackProbabilities(in);
  ASSERT_EQ(bytes.size(), in.size() * kPackedProbabilityBytes);
  auto out = UnpackProbabilities(bytes, in.size());
  ASSERT_TRUE(out.ok()) << out.status().ToString();
  ASSERT_EQ(out->size(), in.size());
  for (size_t i = 0; i < in.size(); ++i) {
    const DynamicProbabilities& p = (*out)[i];
    EXPECT_NEAR(p.p_static, in[i].p_static, 0.5f / 255.f + 1e-6f) << i;
    EXPECT_NEAR(p.p_movable, in[i].p_movable, 0.5f / 255.f + 1e-6f) << i;
    EXPECT_NEAR(p.p_moving, in[i].p_moving, 1.f / 255.f + 1e-6f) << i;
    EXPECT_TRUE(p.IsValid(1e-6f)) << i;
    EXPECT_EQ(p.MostLikely(), in[i].MostLikely()) << i;
  }
  EXPECT_EQ((*out)[2].p_moving, 1.f);  // certain moving: nothing left for the other two
}

TEST(PackedProbabilitiesTest, APairRoundedAbove255GivesWayOnMovable) {
  // 0.5 and 0.5 both round up to 128: p_movable gives way to 127.
  const std::string bytes = PackProbabilities({DynamicProbabilities{0.5f, 0.5f, 0.f}});
  EXPECT_EQ(static_cast<unsigned char>(bytes[0]), 128u);
  EXPECT_EQ(static_cast<unsigned char>(bytes[1]), 127u);
  // An invalid entry is packed as uniform.
  const float nan = std::numeric_limits<float>::quiet_NaN();
  const std::string uniform = PackProbabilities({DynamicProbabilities{nan, 0.f, 0.f}});
  EXPECT_EQ(static_cast<unsigned char>(uniform[0]), 85u);
  EXPECT_EQ(static_cast<unsigned char>(uniform[1]), 85u);
}

TEST(PackedProbabilitiesTest, BadBytesAreRefusedNamingTheFieldAndPoint) {
  auto short_bytes = UnpackProbabilities(std::string(5, '\0'), 3, "frame.probabilities");
  ASSERT_FALSE(short_bytes.ok());
  EXPECT_EQ(short_bytes.status().code(), StatusCode::kInvalidArgument);
  EXPECT_NE(short_bytes.status().message().find("frame.probabilities: expected 2 bytes per point (6), got 5"),
            std::string::npos)
      << short_bytes.status().message();
  std::string over(6, '\0');
  over[2] = static_cast<char>(200);
  over[3] = static_cast<char>(56);  // point 1: 256
  auto too_much = UnpackProbabilities(over, 3, "frame.probabilities");
  ASSERT_FALSE(too_much.ok());
  EXPECT_NE(too_much.status().message().find("frame.probabilities[1]"), std::string::npos)
      << too_much.status().message();
}

}  // namespace
}  // namespace mapserver
