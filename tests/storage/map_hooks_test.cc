// MultiClassMap's persistence hooks: dirty tracking, per-block versions, restore.
#include <gtest/gtest.h>

#include <set>

#include "tests/storage/storage_test_util.h"

namespace mapserver::mapping {
namespace {

using storage::testing::EncodedBlocks;
using storage::testing::LoadKittiFrames;
using storage::testing::TestConfig;

std::unique_ptr<MultiClassMap> NewMap() {
  auto m = MultiClassMap::Create(TestConfig());
  EXPECT_TRUE(m.ok()) << m.status().ToString();
  return m.ok() ? std::move(*m) : nullptr;
}

std::set<BlockKey> KeysOf(const DirtySnapshot& s) {
  std::set<BlockKey> out;
  for (const DirtyBlock& b : s.blocks) out.insert(PackBlockKey(b.coord));
  return out;
}

TEST(MapHooksTest, DirtyBlocksAreExactlyTheChangedOnesWithTheirVersions) {
  auto map = NewMap();
  const auto frames = LoadKittiFrames(3, 1);
  EXPECT_TRUE(map->TakeDirtyBlocks().blocks.empty());
  map->Integrate(frames[0].Input());
  const DirtySnapshot first = map->TakeDirtyBlocks();
  EXPECT_EQ(first.scans, 1u);
  EXPECT_EQ(first.version, 1u);
  EXPECT_EQ(first.blocks.size(), map->Stats().blocks);
  for (const DirtyBlock& b : first.blocks) {
    EXPECT_EQ(b.version, 1u);
    EXPECT_EQ(b.last_scan, 1u);
    StatusOr<BlockHeader> h = DecodeBlockHeader(b.encoded);
    ASSERT_TRUE(h.ok());
    EXPECT_EQ(h->coord, b.coord);
  }
  EXPECT_TRUE(map->TakeDirtyBlocks().blocks.empty());  // taken: clean until the next change

  const IntegrationStats s2 = map->Integrate(frames[1].Input());
  const DirtySnapshot second = map->TakeDirtyBlocks();
  EXPECT_EQ(second.version, 2u);
  std::set<BlockKey> changed;
  EXPECT_TRUE(map->ForEachBlock([&](const Block& b) {
    if (b.version() == 2) changed.insert(PackBlockKey(b.coord()));
  }).ok());
  EXPECT_EQ(KeysOf(second), changed);
  EXPECT_LE(second.blocks.size(), s2.blocks_touched);
  EXPECT_LT(second.blocks.size(), map->Stats().blocks);  // the second scan misses some blocks
  for (const DirtyBlock& b : second.blocks) EXPECT_EQ(b.version, 2u);
}

TEST(MapHooksTest, MarkDirtyGivesBlocksBackAfterAFailedFlush) {
  auto map = NewMap();
  map->Integrate(LoadKittiFrames(1, 1)[0].Input());
  const DirtySnapshot taken = map->TakeDirtyBlocks();
  std::vector<BlockCoord> coords;
  for (const DirtyBlock& b : taken.blocks) coords.push_back(b.coord);
  map->MarkDirty(coords);
  EXPECT_EQ(KeysOf(map->TakeDirtyBlocks()), KeysOf(taken));
}

TEST(MapHooksTest, BlockVersionsAndChangesSince) {
  auto map = NewMap();
  const auto frames = LoadKittiFrames(3, 2);
  for (const auto& f : frames) map->Integrate(f.Input());
  const auto since1 = map->BlocksChangedSince(1);
  size_t expected = 0;
  EXPECT_TRUE(map->ForEachBlock([&](const Block& b) {
    expected += b.version() > 1;
    EXPECT_EQ(map->BlockVersion(b.coord()), b.version());
  }).ok());
  EXPECT_EQ(since1.size(), expected);
  for (size_t i = 1; i < since1.size(); ++i) EXPECT_LE(since1[i - 1].second, since1[i].second);
  EXPECT_TRUE(map->BlocksChangedSince(3).empty());
  EXPECT_FALSE(map->BlockVersion({900000, 0, 0}).has_value());
}

TEST(MapHooksTest, RestoreRejectsBytesOfAnotherBlockAndBadBytes) {
  auto map = NewMap();
  map->Integrate(LoadKittiFrames(1, 1)[0].Input());
  const auto blocks = EncodedBlocks(*map);
  ASSERT_GE(blocks.size(), 2u);
  auto other = NewMap();
  const BlockCoord first = UnpackBlockKey(blocks.begin()->first);
  const std::string& second_bytes = std::next(blocks.begin())->second;
  Status s = other->RestoreBlock(first, second_bytes);
  EXPECT_EQ(s.code(), StatusCode::kDataLoss);
  EXPECT_NE(s.message().find("given for block"), std::string::npos);
  EXPECT_EQ(other->RestoreBlock(first, "garbage").code(), StatusCode::kDataLoss);
  EXPECT_EQ(other->Stats().blocks, 0u);
  ASSERT_TRUE(other->RestoreBlock(first, blocks.begin()->second).ok());
  EXPECT_EQ(other->BlockVersion(first), 1u);
  EXPECT_TRUE(other->TakeDirtyBlocks().blocks.empty());  // restored blocks are clean
}

// Recovery replays scans that some restored blocks already hold: those blocks are left alone,
// the rest get the scan, and the result equals integrating every scan once.
TEST(MapHooksTest, ReplaySkipsBlocksThatAlreadyHoldTheScan) {
  const auto frames = LoadKittiFrames(4, 3);
  auto reference = NewMap();
  for (const auto& f : frames) reference->Integrate(f.Input());

  auto partial = NewMap();  // as of scan 2, except some blocks flushed as of scan 3
  for (size_t i = 0; i < 2; ++i) partial->Integrate(frames[i].Input());
  const auto at2 = EncodedBlocks(*partial);
  partial->Integrate(frames[2].Input());
  const auto at3 = EncodedBlocks(*partial);

  auto recovered = NewMap();
  size_t newer = 0, i = 0;
  for (const auto& [key, bytes] : at3) {
    const bool take_newer = (i++ % 2 == 0) || at2.count(key) == 0;
    newer += take_newer;
    ASSERT_TRUE(recovered->RestoreBlock(UnpackBlockKey(key), take_newer ? bytes : at2.at(key)).ok());
  }
  EXPECT_GT(newer, 0u);
  recovered->RestoreCounters(2, 2);
  for (size_t k = 2; k < frames.size(); ++k) recovered->Integrate(frames[k].Input());
  EXPECT_EQ(recovered->scan_count(), reference->scan_count());
  EXPECT_EQ(recovered->version(), reference->version());
  EXPECT_EQ(EncodedBlocks(*recovered), EncodedBlocks(*reference));
}

}  // namespace
}  // namespace mapserver::mapping
