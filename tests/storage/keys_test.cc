// Spatial keys: Morton codes round-trip, keep byte order = code order, and BIGMIN finds the
// next code inside a box (checked against brute force).
#include "storage/keys.h"

#include <gtest/gtest.h>

#include <random>
#include <set>

namespace mapserver::storage {
namespace {

TEST(KeysTest, MortonRoundTripsAtTheLimits) {
  const int32_t lo = -kBlockPosLimit, hi = kBlockPosLimit - 1;
  for (const BlockPos p : {BlockPos{0, 0, 0}, BlockPos{lo, lo, lo}, BlockPos{hi, hi, hi}, BlockPos{-1, 5, hi},
                           BlockPos{lo, 0, 123456}}) {
    EXPECT_EQ(PosOfMorton(MortonOf(p)), p) << ToString(p);
  }
  EXPECT_LT(MortonOf({lo, lo, lo}), MortonOf({0, 0, 0}));
  EXPECT_LT(MortonOf({0, 0, 0}), MortonOf({hi, hi, hi}));
}

TEST(KeysTest, BigEndianKeysSortLikeTheirNumbers) {
  std::string a = MapPrefix("m"), b = MapPrefix("m");
  AppendBigEndian64(a, 255);
  AppendBigEndian64(b, 256);
  EXPECT_LT(a, b);
  EXPECT_EQ(ReadBigEndian64(b, 2), 256u);
  EXPECT_FALSE(ReadBigEndian64(b, 3).has_value());
  // A map's prefix is never the prefix of another map's keys.
  EXPECT_NE(MapPrefix("ab").substr(0, 2), MapPrefix("a"));
  EXPECT_EQ(PrefixSuccessor(std::string("a\xff\xff", 3)), "b");
}

TEST(KeysTest, NextMortonInBoxMatchesBruteForce) {
  std::mt19937 rng(1);
  std::uniform_int_distribution<int32_t> corner(-6, 6), extent(0, 5);
  for (int trial = 0; trial < 200; ++trial) {
    BlockBox box;
    box.min = {corner(rng), corner(rng), corner(rng)};
    box.max = {box.min.x + extent(rng), box.min.y + extent(rng), box.min.z + extent(rng)};
    std::set<uint64_t> inside;
    for (int32_t x = box.min.x; x <= box.max.x; ++x)
      for (int32_t y = box.min.y; y <= box.max.y; ++y)
        for (int32_t z = box.min.z; z <= box.max.z; ++z) inside.insert(MortonOf({x, y, z}));
    // Probe every code around the box's range that lies outside the box.
    std::uniform_int_distribution<int32_t> near(-9, 12);
    for (int probe = 0; probe < 300; ++probe) {
      const uint64_t code = MortonOf({near(rng), near(rng), near(rng)});
      if (inside.count(code)) continue;
      const auto it = inside.upper_bound(code);
      const std::optional<uint64_t> expected = it == inside.end() ? std::nullopt : std::optional<uint64_t>(*it);
      EXPECT_EQ(NextMortonInBox(code, box), expected) << "trial " << trial << " code " << code;
    }
  }
}

TEST(KeysTest, ValidationNamesTheField) {
  EXPECT_EQ(ValidateId("map_id", "").code(), StatusCode::kInvalidArgument);
  EXPECT_NE(ValidateId("map_id", std::string(256, 'x')).message().find("map_id"), std::string::npos);
  EXPECT_TRUE(ValidateId("map_id", std::string(255, 'x')).ok());
  EXPECT_FALSE(ValidateBlockPos({kBlockPosLimit, 0, 0}).ok());
  EXPECT_FALSE(ValidateBlockBox({{1, 0, 0}, {0, 0, 0}}).ok());
}

}  // namespace
}  // namespace mapserver::storage
