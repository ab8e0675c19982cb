// The block cache of MultiClassMap (bounded memory): a map whose budget is a fraction of its size
// gives the same cells, versions and change lists as one that holds every block, keeps its
// resident bytes within the budget after each flush, never evicts a block that is not stored,
// and never replaces a stored block it cannot read by an empty one.
//
// The scans are synthetic: a sensor driving down a straight street between two walls (with a
// parked car that leaves half-way, so that cells get break points), out and back, so that the
// way back integrates into blocks evicted on the way out.
#include <gtest/gtest.h>

#include <atomic>
#include <map>
#include <mutex>
#include <random>
#include <thread>

#include "server/core/mapping/block_codec.h"
#include "server/core/mapping/multi_class_map.h"
#include "tests/core/mapping/map_test_util.h"

namespace mapserver::mapping {
namespace {

using testing::MakeMap;
using testing::SmallConfig;

// The stored map: what a flush wrote, by block.
class MemorySource : public BlockSource {
 public:
  StatusOr<std::vector<std::optional<std::string>>> LoadBlocks(std::span<const BlockCoord> coords) override {
    std::lock_guard lock(mutex_);
    loads_ += coords.size();
    if (fail_) return UnavailableError("synthetic store failure");
    std::vector<std::optional<std::string>> out;
    for (const BlockCoord& c : coords) {
      const auto it = blocks_.find(PackBlockKey(c));
      out.push_back(it == blocks_.end() ? std::nullopt : std::optional<std::string>(it->second));
    }
    return out;
  }
  void Put(const DirtyBlock& b) {
    std::lock_guard lock(mutex_);
    blocks_[PackBlockKey(b.coord)] = b.encoded;
  }
  std::string Get(const BlockCoord& c) {
    std::lock_guard lock(mutex_);
    return blocks_[PackBlockKey(c)];
  }
  void set_fail(bool fail) {
    std::lock_guard lock(mutex_);
    fail_ = fail;
  }
  size_t loads() {
    std::lock_guard lock(mutex_);
    return loads_;
  }

 private:
  std::mutex mutex_;
  std::map<BlockKey, std::string> blocks_;
  size_t loads_ = 0;
  bool fail_ = false;
};

// A flush: the dirty blocks into the source, then marked stored, then the budget trimmed.
void Flush(MultiClassMap& map, MemorySource& source) {
  DirtySnapshot snap = map.TakeDirtyBlocks();
  std::vector<std::pair<BlockCoord, uint64_t>> stored;
  for (const DirtyBlock& b : snap.blocks) {
    source.Put(b);
    stored.emplace_back(b.coord, b.version);
  }
  map.BlocksStored(stored);
  map.TrimToBudget();
}

// Synthetic street scan number `i` of `n` (out for the first half, back for the second).
struct StreetScan {
  std::vector<PointXYZI> points;
  std::vector<DynamicProbabilities> probabilities;
  Transform3d T_map_sensor = Transform3d::Identity();
  ScanInput input() const { return {points, probabilities, T_map_sensor}; }
};

StreetScan SyntheticStreetScan(int i, int n) {
  const int half = n / 2;
  const double x_m = i < half ? 0.8 * i : 0.8 * (n - 1 - i) + 0.3;
  StreetScan s;
  s.T_map_sensor.translation() = Eigen::Vector3d(x_m, 0.0, 0.0);
  std::mt19937 rng(static_cast<uint32_t>(i));
  std::uniform_real_distribution<float> along(-8.f, 8.f), up(-1.2f, 2.f);
  for (int k = 0; k < 900; ++k) {
    const float dx = along(rng);
    const float side = (k % 2 == 0) ? 4.f : -4.f;
    s.points.push_back({dx, side, up(rng), 0.5f});
    s.probabilities.push_back(DynamicProbabilities::Certain(DynamicType::kStatic));
  }
  for (int k = 0; k < 300; ++k) {  // ground
    s.points.push_back({along(rng), along(rng) * 0.45f, -1.5f, 0.2f});
    s.probabilities.push_back(DynamicProbabilities::Certain(DynamicType::kStatic));
  }
  // A car parked at x 20..24 m on the way out, gone on the way back.
  if (i < half) {
    for (int k = 0; k < 200; ++k) {
      const float car_x = 20.f + static_cast<float>(k % 20) * 0.2f - static_cast<float>(x_m);
      if (std::abs(car_x) > 9.f) continue;
      s.points.push_back({car_x, 2.f, -1.f + static_cast<float>(k / 20) * 0.15f, 0.4f});
      s.probabilities.push_back(DynamicProbabilities::Certain(DynamicType::kMovable));
    }
  }
  return s;
}

constexpr int kScans = 160;

std::vector<StreetScan> Street() {
  std::vector<StreetScan> scans;
  for (int i = 0; i < kScans; ++i) scans.push_back(SyntheticStreetScan(i, kScans));
  return scans;
}

std::map<BlockKey, std::string> Encoded(const MultiClassMap& map) {
  std::map<BlockKey, std::string> out;
  const Status read = map.ForEachBlock([&](const Block& b) { out[PackBlockKey(b.coord())] = EncodeBlock(b); });
  EXPECT_TRUE(read.ok()) << read.ToString();
  return out;
}

std::vector<std::tuple<int32_t, int32_t, int32_t, float, uint32_t>> Region(const MultiClassMap& map) {
  RegionFilter everything;
  everything.min_reflectance = 0.f;
  const Eigen::AlignedBox3d box(Eigen::Vector3d(-20, -10, -3), Eigen::Vector3d(150, 10, 3));
  std::vector<std::tuple<int32_t, int32_t, int32_t, float, uint32_t>> out;
  for (const CellReading& r : map.ReadRegion(box, everything)) {
    out.emplace_back(r.cell.x, r.cell.y, r.cell.z, r.estimate.reflectance, r.estimate.last_break_scan);
  }
  std::sort(out.begin(), out.end());
  return out;
}

struct CachedMap {
  std::unique_ptr<MultiClassMap> map;
  MemorySource* source = nullptr;
  std::shared_ptr<MemoryBudget> budget;
  std::atomic<int> pressure{0};
};

void MakeCached(CachedMap& m, size_t budget_bytes) {
  m.map = MakeMap(SmallConfig());
  auto source = std::make_unique<MemorySource>();
  m.source = source.get();
  m.budget = std::make_shared<MemoryBudget>(budget_bytes);
  m.map->EnableBlockCache({std::move(source), m.budget, [&m] { ++m.pressure; }});
}

class BlockCacheTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    scans_ = new std::vector<StreetScan>(Street());
    reference_ = MakeMap(SmallConfig()).release();
    for (const StreetScan& s : *scans_) reference_->Integrate(s.input());
  }
  static void TearDownTestSuite() {
    delete reference_;
    delete scans_;
  }
  static std::vector<StreetScan>* scans_;
  static MultiClassMap* reference_;
};
std::vector<StreetScan>* BlockCacheTest::scans_ = nullptr;
MultiClassMap* BlockCacheTest::reference_ = nullptr;

TEST_F(BlockCacheTest, AMapFourTimesItsBudgetEqualsTheUnboundedMap) {
  const MapStats full = reference_->Stats();
  ASSERT_GT(full.blocks, 200u);
  CachedMap cached;
  MakeCached(cached, full.memory_bytes / 4);
  size_t max_after_flush = 0;
  for (int i = 0; i < kScans; ++i) {
    const IntegrationStats st = cached.map->Integrate((*scans_)[static_cast<size_t>(i)].input());
    EXPECT_EQ(st.blocks_unavailable, 0u);
    if (i % 4 == 3) {
      Flush(*cached.map, *cached.source);
      max_after_flush = std::max(max_after_flush, cached.budget->used_bytes());
    }
  }
  Flush(*cached.map, *cached.source);
  const MapStats st = cached.map->Stats();
  EXPECT_GT(st.block_evictions, 100u);
  EXPECT_GT(st.block_loads, 20u);  // the way back integrates into evicted blocks
  EXPECT_LT(st.resident_blocks, st.blocks);
  EXPECT_LE(max_after_flush, cached.budget->limit_bytes());
  EXPECT_EQ(st.blocks, full.blocks);
  EXPECT_EQ(st.known_cells, full.known_cells);
  EXPECT_EQ(st.rich_cells, full.rich_cells);
  EXPECT_EQ(st.version, full.version);

  // Cells, break points, versions: the same, resident or not.
  EXPECT_EQ(Region(*cached.map), Region(*reference_));
  EXPECT_EQ(Encoded(*cached.map), Encoded(*reference_));
  EXPECT_EQ(cached.map->BlocksChangedSince(0), reference_->BlocksChangedSince(0));
  EXPECT_EQ(cached.map->BlocksChangedSince(full.version / 2), reference_->BlocksChangedSince(full.version / 2));
  const BlockCoord first_block = BlockOfCell(cached.map->CellOfPoint(Eigen::Vector3d(0.5, 4.0, 0.5)));
  EXPECT_EQ(cached.map->BlockVersion(first_block), reference_->BlockVersion(first_block));
  size_t cells_with_breaks = 0;
  for (const auto& cell : Region(*reference_)) cells_with_breaks += std::get<4>(cell) > 1 ? 1 : 0;
  EXPECT_GT(cells_with_breaks, 0u);  // the departed car left break points to compare
}

TEST_F(BlockCacheTest, BlocksNotYetStoredAreNeverEvicted) {
  CachedMap cached;
  MakeCached(cached, reference_->Stats().memory_bytes / 8);
  for (int i = 0; i < 60; ++i) cached.map->Integrate((*scans_)[static_cast<size_t>(i)].input());
  // No flush: every block is dirty, so the budget is exceeded and the map asks for a flush.
  MapStats st = cached.map->Stats();
  EXPECT_EQ(st.block_evictions, 0u);
  EXPECT_EQ(st.resident_blocks, st.blocks);
  EXPECT_GT(cached.pressure.load(), 0);
  Flush(*cached.map, *cached.source);
  st = cached.map->Stats();
  EXPECT_GT(st.block_evictions, 0u);
  EXPECT_LE(cached.budget->used_bytes(), cached.budget->limit_bytes());
}

TEST_F(BlockCacheTest, AnUnreadableStoredBlockIsLeftAloneNotReplaced) {
  CachedMap cached;
  MakeCached(cached, 1);  // evict every clean block
  const StreetScan& scan = (*scans_)[0];
  cached.map->Integrate(scan.input());
  Flush(*cached.map, *cached.source);
  ASSERT_EQ(cached.map->Stats().resident_blocks, 0u);
  RegionFilter everything;
  everything.min_reflectance = 0.f;
  const std::vector<CellReading> near = cached.map->ReadRegion(
      Eigen::AlignedBox3d(Eigen::Vector3d(-1, 3, -1), Eigen::Vector3d(1, 5, 1)), everything);
  ASSERT_FALSE(near.empty());
  const CellIndex known = near.front().cell;
  cached.map->TrimToBudget();  // the blocks the read loaded go again
  ASSERT_EQ(cached.map->Stats().resident_blocks, 0u);
  const BlockCoord some_block = BlockOfCell(known);
  const std::string stored_before = cached.source->Get(some_block);
  ASSERT_FALSE(stored_before.empty());

  cached.source->set_fail(true);
  const IntegrationStats st = cached.map->Integrate(scan.input());
  EXPECT_EQ(st.blocks_unavailable, st.blocks_touched);
  EXPECT_EQ(cached.map->TakeDirtyBlocks().blocks.size(), 0u);  // nothing to overwrite the store with
  EXPECT_FALSE(cached.map->ReadCell(known).has_value());
  EXPECT_FALSE(cached.map->ForEachBlock([](const Block&) {}).ok());

  cached.source->set_fail(false);
  EXPECT_EQ(cached.source->Get(some_block), stored_before);
  EXPECT_TRUE(cached.map->ReadCell(known).has_value());
}

TEST_F(BlockCacheTest, ReadersDuringEvictionSeeWholeBlocksAndTheMapEndsTheSame) {
  CachedMap cached;
  MakeCached(cached, reference_->Stats().memory_bytes / 6);
  std::atomic<bool> done{false};
  std::atomic<size_t> reads{0};
  std::thread reader([&] {
    RegionFilter everything;
    everything.min_reflectance = 0.f;
    while (!done.load()) {
      for (double x = -10; x < 140 && !done.load(); x += 20) {
        const auto cells = cached.map->ReadRegion(
            Eigen::AlignedBox3d(Eigen::Vector3d(x, -6, -3), Eigen::Vector3d(x + 20, 6, 3)), everything);
        for (const CellReading& r : cells) {
          const double sum = double{r.estimate.types.p_static} + double{r.estimate.types.p_movable} +
                             double{r.estimate.types.p_moving};
          EXPECT_NEAR(sum, 1.0, 1e-3);
        }
        reads += cells.size();
      }
    }
  });
  for (int i = 0; i < kScans; ++i) {
    cached.map->Integrate((*scans_)[static_cast<size_t>(i)].input());
    if (i % 3 == 2) Flush(*cached.map, *cached.source);
  }
  done = true;
  reader.join();
  Flush(*cached.map, *cached.source);
  EXPECT_GT(reads.load(), 0u);
  EXPECT_GT(cached.map->Stats().block_evictions, 0u);
  EXPECT_EQ(Encoded(*cached.map), Encoded(*reference_));
}

}  // namespace
}  // namespace mapserver::mapping
