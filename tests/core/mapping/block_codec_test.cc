// The block codec on maps built from real KITTI scans: exact round trips, and errors (never
// crashes) for every truncation and for bit flips.
#include "server/core/mapping/block_codec.h"

#include <gtest/gtest.h>

#include <bit>
#include <limits>
#include <random>

#include "tests/storage/storage_test_util.h"

namespace mapserver::mapping {
namespace {

using storage::testing::EncodedBlocks;
using storage::testing::ExpectSameCells;
using storage::testing::ExpectSameEstimate;
using storage::testing::LoadKittiFrames;
using storage::testing::TestConfig;

class BlockCodecTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    auto m = MultiClassMap::Create(TestConfig());
    ASSERT_TRUE(m.ok()) << m.status().ToString();
    map_ = std::move(*m).release();
    for (const auto& f : LoadKittiFrames(8, 7)) map_->Integrate(f.Input());
  }
  static void TearDownTestSuite() {
    delete map_;
    map_ = nullptr;
  }
  static MultiClassMap* map_;
};
MultiClassMap* BlockCodecTest::map_ = nullptr;

TEST_F(BlockCodecTest, RealMapHasCompactAndRichCellsWithBreaks) {
  const MapStats s = map_->Stats();
  EXPECT_GT(s.blocks, 100u);
  EXPECT_GT(s.rich_cells, 1000u);
  EXPECT_GT(s.known_cells, 10 * s.rich_cells);
  size_t broken = 0;  // rich cells whose segment started after the first scan
  EXPECT_TRUE(map_->ForEachBlock([&](const Block& b) {
    b.ForEachCell(map_->config(), [&](uint32_t, const CellEstimate& e) { broken += e.hits > 0.f && e.last_break_scan > 1; });
  }).ok());
  EXPECT_GT(broken, 100u);
}

TEST_F(BlockCodecTest, EveryBlockRoundTripsBitExactly) {
  size_t cells = 0, blocks = 0;
  EXPECT_TRUE(map_->ForEachBlock([&](const Block& b) {
    const std::string bytes = EncodeBlock(b);
    StatusOr<std::unique_ptr<Block>> back = DecodeBlock(bytes, map_->config());
    ASSERT_TRUE(back.ok()) << back.status().ToString();
    const Block& d = **back;
    EXPECT_EQ(d.coord(), b.coord());
    EXPECT_EQ(d.version(), b.version());
    EXPECT_EQ(d.last_scan(), b.last_scan());
    EXPECT_EQ(d.known_cells(), b.known_cells());
    EXPECT_EQ(d.rich_cells(), b.rich_cells());
    EXPECT_EQ(EncodeBlock(d), bytes);
    b.ForEachCell(map_->config(), [&](uint32_t local, const CellEstimate& e) {
      ASSERT_TRUE(d.Knows(local));
      ExpectSameEstimate(e, d.Estimate(local, map_->config()), "local " + std::to_string(local));
      ++cells;
    });
    ++blocks;
  }).ok());
  EXPECT_EQ(cells, map_->Stats().known_cells);
  EXPECT_EQ(blocks, map_->Stats().blocks);
}

TEST_F(BlockCodecTest, HeaderAloneGivesCoordinatesAndVersion) {
  EXPECT_TRUE(map_->ForEachBlock([&](const Block& b) {
    StatusOr<BlockHeader> h = DecodeBlockHeader(EncodeBlock(b));
    ASSERT_TRUE(h.ok()) << h.status().ToString();
    EXPECT_EQ(h->coord, b.coord());
    EXPECT_EQ(h->version, b.version());
    EXPECT_EQ(h->last_scan, b.last_scan());
  }).ok());
}

// The restored windows and older summaries carry on exactly: integrating more scans into a
// restored copy gives the same map as integrating them into the original.
TEST_F(BlockCodecTest, RestoredMapContinuesExactlyLikeTheOriginal) {
  auto original = MultiClassMap::Create(TestConfig());
  auto restored = MultiClassMap::Create(TestConfig());
  ASSERT_TRUE(original.ok() && restored.ok());
  const auto frames = LoadKittiFrames(10, 11);
  for (size_t i = 0; i < 6; ++i) (*original)->Integrate(frames[i].Input());
  for (const auto& [key, bytes] : EncodedBlocks(**original)) {
    ASSERT_TRUE((*restored)->RestoreBlock(UnpackBlockKey(key), bytes).ok());
  }
  (*restored)->RestoreCounters((*original)->scan_count(), (*original)->version());
  for (size_t i = 6; i < frames.size(); ++i) {
    (*original)->Integrate(frames[i].Input());
    (*restored)->Integrate(frames[i].Input());
  }
  EXPECT_EQ(EncodedBlocks(**original), EncodedBlocks(**restored));
  EXPECT_GT(ExpectSameCells(**original, **restored), 100000u);
}

std::vector<std::string> SomeEncodedBlocks(const MultiClassMap& map, size_t n) {
  std::vector<std::string> out;
  for (const auto& [key, bytes] : EncodedBlocks(map)) {
    if (out.size() == n) break;
    out.push_back(bytes);
  }
  return out;
}

TEST_F(BlockCodecTest, EveryTruncationIsDataLossNamingAByte) {
  for (const std::string& bytes : SomeEncodedBlocks(*map_, 20)) {
    for (size_t len = 0; len < bytes.size(); ++len) {
      StatusOr<std::unique_ptr<Block>> r = DecodeBlock(std::string_view(bytes).substr(0, len), map_->config());
      ASSERT_FALSE(r.ok()) << len;
      EXPECT_EQ(r.status().code(), StatusCode::kDataLoss);
      EXPECT_NE(r.status().message().find("byte"), std::string::npos) << r.status().message();
    }
  }
}

TEST_F(BlockCodecTest, BitFlipsAreDetected) {
  std::mt19937 rng(3);
  for (const std::string& bytes : SomeEncodedBlocks(*map_, 50)) {
    for (int k = 0; k < 40; ++k) {
      std::string bad = bytes;
      const size_t bit = std::uniform_int_distribution<size_t>(0, bad.size() * 8 - 1)(rng);
      bad[bit / 8] = static_cast<char>(bad[bit / 8] ^ (1 << (bit % 8)));
      StatusOr<std::unique_ptr<Block>> r = DecodeBlock(bad, map_->config());
      ASSERT_FALSE(r.ok()) << "bit " << bit;
      EXPECT_EQ(r.status().code(), StatusCode::kDataLoss);
    }
  }
}

// CRC-32 as the codec computes it, to forge a valid checksum over corrupted contents.
uint32_t Crc32(std::string_view bytes) {
  uint32_t c = 0xFFFFFFFFu;
  for (char ch : bytes) {
    c ^= static_cast<uint8_t>(ch);
    for (int k = 0; k < 8; ++k) c = (c & 1u) ? 0xEDB88320u ^ (c >> 1) : c >> 1;
  }
  return c ^ 0xFFFFFFFFu;
}
// The stored checksum is the standard CRC-32 of the bytes before it (blocks written by any
// version of the codec stay readable).
TEST_F(BlockCodecTest, ChecksumIsTheStandardCrc32OfTheBody) {
  EXPECT_EQ(Crc32("123456789"), 0xCBF43926u);  // the CRC-32 check value
  size_t checked = 0;
  for (const std::string& bytes : SomeEncodedBlocks(*map_, 50)) {
    uint32_t stored = 0;
    for (size_t i = 0; i < 4; ++i) stored |= uint32_t{static_cast<uint8_t>(bytes[bytes.size() - 4 + i])} << (8 * i);
    EXPECT_EQ(stored, Crc32(std::string_view(bytes).substr(0, bytes.size() - 4)));
    ++checked;
  }
  EXPECT_EQ(checked, 50u);
}

void ResealChecksum(std::string& bytes) {
  const uint32_t crc = Crc32(std::string_view(bytes).substr(0, bytes.size() - 4));
  for (size_t i = 0; i < 4; ++i) bytes[bytes.size() - 4 + i] = static_cast<char>((crc >> (8 * i)) & 0xFFu);
}

// Corruption that the checksum cannot see (e.g. a writer bug): the structural checks still give
// an error or a well-formed block, never a crash or an out-of-bounds read (run under ASan).
TEST_F(BlockCodecTest, ResealedCorruptionNeverCrashes) {
  std::mt19937 rng(5);
  size_t rejected = 0, total = 0;
  for (const std::string& bytes : SomeEncodedBlocks(*map_, 50)) {
    ASSERT_TRUE(DecodeBlock(bytes, map_->config()).ok());
    for (int k = 0; k < 60; ++k) {
      std::string bad = bytes;
      const size_t at = std::uniform_int_distribution<size_t>(0, bad.size() - 5)(rng);
      bad[at] = static_cast<char>(std::uniform_int_distribution<int>(0, 255)(rng));
      ResealChecksum(bad);
      StatusOr<std::unique_ptr<Block>> r = DecodeBlock(bad, map_->config());
      ++total;
      if (!r.ok()) {
        ++rejected;
        EXPECT_EQ(r.status().code(), StatusCode::kDataLoss);
        EXPECT_NE(r.status().message().find("byte"), std::string::npos) << r.status().message();
      } else {
        (*r)->ForEachCell(map_->config(), [](uint32_t, const CellEstimate&) {});
      }
    }
  }
  EXPECT_GT(rejected, 0u);
  EXPECT_LT(rejected, total);  // most float changes are well-formed
}

TEST_F(BlockCodecTest, StructuralErrorsNameTheirOffset) {
  const std::string bytes = SomeEncodedBlocks(*map_, 1).front();
  std::string bad_format = bytes;
  bad_format[0] = 9;
  ResealChecksum(bad_format);
  StatusOr<std::unique_ptr<Block>> r = DecodeBlock(bad_format, map_->config());
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().message().find("unknown format 9 at byte 0"), std::string::npos) << r.status().message();

  std::string bad_count = bytes;
  const size_t count_at = 1 + 12 + 8 + 4 + 64;
  bad_count[count_at] = static_cast<char>(bad_count[count_at] + 1);
  ResealChecksum(bad_count);
  r = DecodeBlock(bad_count, map_->config());
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().message().find("at byte " + std::to_string(count_at)), std::string::npos) << r.status().message();

  std::string trailing = bytes.substr(0, bytes.size() - 4) + "x" + bytes.substr(bytes.size() - 4);
  ResealChecksum(trailing);
  r = DecodeBlock(trailing, map_->config());
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().message().find("trailing"), std::string::npos) << r.status().message();
}

TEST_F(BlockCodecTest, WindowLongerThanTheConfigIsRejected) {
  MapConfig narrow = TestConfig();
  narrow.break_window = 2;
  size_t rejected = 0;
  EXPECT_TRUE(map_->ForEachBlock([&](const Block& b) {
    if (b.rich_cells() == 0 || rejected > 5) return;
    StatusOr<std::unique_ptr<Block>> r = DecodeBlock(EncodeBlock(b), narrow);
    if (!r.ok()) {
      ++rejected;
      EXPECT_NE(r.status().message().find("break_window"), std::string::npos);
    }
  }).ok());
  EXPECT_GT(rejected, 0u);
}

// Byte offsets in a format v1 block (block_codec.h) of the first rich cell's totals and of the
// first compact cell's length_m; 0 when the block has no such cell.
struct CellOffsets {
  size_t rich_totals = 0;
  size_t compact_length = 0;
};
CellOffsets FindCellOffsets(const std::string& bytes) {
  constexpr size_t kCountAt = 1 + 12 + 8 + 4 + 64;
  uint32_t count = 0;
  for (size_t i = 0; i < 4; ++i) count |= uint32_t{static_cast<uint8_t>(bytes[kCountAt + i])} << (8 * i);
  CellOffsets found;
  size_t pos = kCountAt + 4;
  for (uint32_t c = 0; c < count && pos < bytes.size(); ++c) {
    if (bytes[pos] == 0) {  // compact: tag, f32 length_m, u16 misses, u16 scans
      if (found.compact_length == 0) found.compact_length = pos + 1;
      pos += 1 + 8;
      continue;
    }
    // rich: tag, u32 older.count, f64 sum_z[4], f64 sum_entropy, f32 totals[4], u32, u8 n, ...
    if (found.rich_totals == 0) found.rich_totals = pos + 1 + 4 + 32 + 8;
    const auto n = static_cast<uint8_t>(bytes[pos + 1 + 4 + 32 + 8 + 16 + 4]);
    pos += 1 + 4 + 32 + 8 + 16 + 4 + 1 + size_t{n} * 40;
  }
  return found;
}

void PutFloat(std::string& bytes, size_t at, float v) {
  const auto u = std::bit_cast<uint32_t>(v);
  for (size_t i = 0; i < 4; ++i) bytes[at + i] = static_cast<char>((u >> (8 * i)) & 0xFFu);
}

// Found by tests/fuzz/block_codec_fuzzer (docs/fuzzing.md): a rich cell whose stored miss total
// was negative (-3.56262e+24 in the fuzzer's block, with a valid checksum) decoded fine; the
// next scan whose rays only crossed the cell compacted it and cast the total to uint16_t
// (undefined behaviour; an infinite total would never have stopped halving). Now every amount
// that is never negative or non-finite when encoded makes the block DATA_LOSS at its byte.
TEST_F(BlockCodecTest, FuzzNegativeOrNonFiniteCellValuesAreDataLossAtTheirByte) {
  std::string rich_block, compact_block;
  CellOffsets rich, compact;
  EXPECT_TRUE(map_->ForEachBlock([&](const Block& b) {
    const std::string bytes = EncodeBlock(b);
    const CellOffsets o = FindCellOffsets(bytes);
    if (rich_block.empty() && o.rich_totals != 0) rich_block = bytes, rich = o;
    if (compact_block.empty() && o.compact_length != 0) compact_block = bytes, compact = o;
  }).ok());
  ASSERT_FALSE(rich_block.empty() || compact_block.empty());
  // The offsets are right: the untouched blocks decode, and a total is found where expected.
  ASSERT_TRUE(DecodeBlock(rich_block, map_->config()).ok());
  ASSERT_TRUE(DecodeBlock(compact_block, map_->config()).ok());

  const float kBad[] = {-3.56262e24f, -1.f, std::numeric_limits<float>::infinity(),
                        std::numeric_limits<float>::quiet_NaN()};
  for (const float bad : kBad) {
    SCOPED_TRACE(bad);
    std::string bytes = rich_block;
    const size_t misses_at = rich.rich_totals + 4;  // totals: hits, misses, static_weight, length_m
    PutFloat(bytes, misses_at, bad);
    ResealChecksum(bytes);
    StatusOr<std::unique_ptr<Block>> r = DecodeBlock(bytes, map_->config());
    ASSERT_FALSE(r.ok());
    EXPECT_EQ(r.status().code(), StatusCode::kDataLoss);
    EXPECT_NE(r.status().message().find("rich totals is "), std::string::npos) << r.status().message();
    EXPECT_NE(r.status().message().find("at byte " + std::to_string(misses_at)), std::string::npos)
        << r.status().message();
    // Recovery gets the same error instead of a block that breaks the next scan.
    auto map = MultiClassMap::Create(map_->config());
    ASSERT_TRUE(map.ok());
    StatusOr<BlockHeader> header = DecodeBlockHeader(bytes);
    ASSERT_TRUE(header.ok());
    EXPECT_EQ((*map)->RestoreBlock(header->coord, bytes).code(), StatusCode::kDataLoss);

    bytes = compact_block;
    PutFloat(bytes, compact.compact_length, bad);
    ResealChecksum(bytes);
    r = DecodeBlock(bytes, map_->config());
    ASSERT_FALSE(r.ok());
    EXPECT_NE(r.status().message().find("compact length_m is "), std::string::npos) << r.status().message();
    EXPECT_NE(r.status().message().find("at byte " + std::to_string(compact.compact_length)), std::string::npos)
        << r.status().message();
  }
}

}  // namespace
}  // namespace mapserver::mapping
