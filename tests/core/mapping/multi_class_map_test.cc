#include "server/core/mapping/multi_class_map.h"

#include <gtest/gtest.h>

#include "server/core/mapping/block_codec.h"
#include "tests/core/mapping/map_test_util.h"

#include <atomic>
#include <climits>
#include <string>
#include <vector>
#include <cmath>
#include <random>
#include <set>
#include <tuple>
#include <thread>

namespace mapserver::mapping {
namespace {

using testing::MakeMap;
using testing::SmallConfig;

ScanInput Input(const std::vector<PointXYZI>& pts, const std::vector<DynamicProbabilities>& probs = {},
                const Transform3d& T = Transform3d::Identity()) {
  ScanInput in;
  in.points_sensor = pts;
  in.probabilities = probs;
  in.T_map_sensor = T;
  return in;
}

TEST(MultiClassMapTest, RejectsInvalidConfig) {
  MapConfig c;
  c.voxel_size_m = -1;
  auto m = MultiClassMap::Create(c);
  ASSERT_FALSE(m.ok());
  EXPECT_NE(m.status().message().find("voxel_size_m"), std::string::npos);
}

TEST(MultiClassMapTest, OneRayGivesMissesAlongAndAHitAtTheEnd) {
  auto map = MakeMap(SmallConfig());
  const std::vector<PointXYZI> pts{{1.05f, 0.05f, 0.05f, 0.f}};
  const IntegrationStats s = map->Integrate(Input(pts));
  EXPECT_EQ(s.scan, 1u);
  EXPECT_EQ(s.rays.hits, 1u);
  EXPECT_EQ(s.cells_touched, 11u);  // cells x = 0..10
  for (int x = 0; x < 10; ++x) {
    auto e = map->ReadCell({x, 0, 0});
    ASSERT_TRUE(e.has_value()) << x;
    EXPECT_EQ(e->hits, 0.f);
    EXPECT_EQ(e->misses, 1.f);
    EXPECT_EQ(e->reflectance_reflection, 0.f);
  }
  auto hit = map->ReadCell({10, 0, 0});
  ASSERT_TRUE(hit.has_value());
  EXPECT_EQ(hit->hits, 1.f);
  EXPECT_EQ(hit->misses, 0.f);
  EXPECT_FLOAT_EQ(hit->reflectance_reflection, 1.f);
  EXPECT_EQ(hit->most_likely, DynamicType::kStatic);
  EXPECT_EQ(hit->last_break_scan, 1u);
  EXPECT_FALSE(map->ReadCell({11, 0, 0}).has_value());
  EXPECT_FALSE(map->ReadCell({0, 1, 0}).has_value());
  const MapStats st = map->Stats();
  EXPECT_EQ(st.known_cells, 11u);
  EXPECT_EQ(st.rich_cells, 1u);  // traversed cells stay compact
}

TEST(MultiClassMapTest, RaysBeyondMaxRangeGiveOnlyMisses) {
  auto map = MakeMap(SmallConfig());
  const std::vector<PointXYZI> pts{{25.f, 0.05f, 0.05f, 0.f}};
  const IntegrationStats s = map->Integrate(Input(pts));
  EXPECT_EQ(s.rays.clipped, 1u);
  EXPECT_EQ(s.rays.hits, 0u);
  EXPECT_EQ(map->Stats().rich_cells, 0u);
  EXPECT_TRUE(map->ReadCell({99, 0, 0}).has_value());   // 9.9..10.0 m: last traversed cell
  EXPECT_FALSE(map->ReadCell({100, 0, 0}).has_value());  // beyond max range
}

TEST(MultiClassMapTest, SkipsNonFiniteAndTooClosePoints) {
  auto map = MakeMap(SmallConfig());
  const float nan = std::nanf("");
  const std::vector<PointXYZI> pts{{nan, 0, 0, 0}, {0.01f, 0, 0, 0}, {1.f, 0.05f, 0.05f, 0}};
  const IntegrationStats s = map->Integrate(Input(pts));
  EXPECT_EQ(s.rays.skipped, 2u);
  EXPECT_EQ(s.rays.hits, 1u);
}

TEST(MultiClassMapTest, CellsWithManyMissesStayCompact) {
  auto map = MakeMap(SmallConfig(0.2));
  // 2000 rays per scan start in the sensor's cell; after 40 scans it has 80000 misses, more than
  // a compact cell counts, and must still be a compact free cell (memory stays bounded).
  std::vector<PointXYZI> pts;
  for (int i = 0; i < 2000; ++i) {
    const float a = 0.00314f * static_cast<float>(i);
    pts.push_back({3.f * std::cos(a), 3.f * std::sin(a), 0.1f, 0.f});
  }
  for (int s = 0; s < 40; ++s) map->Integrate(Input(pts));
  auto origin = map->ReadCell({0, 0, 0});
  ASSERT_TRUE(origin);
  EXPECT_EQ(origin->hits, 0.f);
  EXPECT_GT(origin->misses, 30000.f);
  EXPECT_EQ(origin->reflectance_reflection, 0.f);
  const MapStats st = map->Stats();
  RegionFilter all;
  all.min_reflectance = -1.f;
  size_t cells_with_hits = 0;
  for (const CellReading& r : map->ReadRegion(
           Eigen::AlignedBox3d(Eigen::Vector3d(-5, -5, -1), Eigen::Vector3d(5, 5, 1)), all)) {
    cells_with_hits += r.estimate.hits > 0.f ? 1 : 0;
  }
  EXPECT_GT(cells_with_hits, 0u);
  EXPECT_EQ(st.rich_cells, cells_with_hits);  // only cells with hits are rich
}

TEST(MultiClassMapTest, DynamicProbabilitiesSetTheCellType) {
  auto map = MakeMap(SmallConfig());
  const std::vector<PointXYZI> pts{{2.05f, 0.05f, 0.05f, 0.f}, {0.05f, 2.05f, 0.05f, 0.f}};
  const std::vector<DynamicProbabilities> probs{{0.1f, 0.2f, 0.7f}, {0.1f, 0.8f, 0.1f}};
  map->Integrate(Input(pts, probs));
  auto moving = map->ReadCell({20, 0, 0});
  auto movable = map->ReadCell({0, 20, 0});
  ASSERT_TRUE(moving && movable);
  EXPECT_EQ(moving->most_likely, DynamicType::kMoving);
  EXPECT_EQ(movable->most_likely, DynamicType::kMovable);
  EXPECT_NEAR(moving->types.p_moving, 0.7f, 1e-4);
  // ch. 6 static reflectance counts the dynamic part of a hit as a miss.
  EXPECT_NEAR(moving->reflectance_static, 0.1f, 1e-5);
}

TEST(MultiClassMapTest, EstimatorsOnAHandComputedCell) {
  MapConfig c = SmallConfig(0.2);
  c.breaks.method = BreakMethod::kNone;  // keep both scans in the cell
  auto map = MakeMap(c);
  // Scan 1: two hits in cell (10,0,0) (x in [2.0, 2.2)). Scan 2: three rays through it.
  map->Integrate(Input({{2.05f, 0.05f, 0.05f, 0}, {2.15f, 0.05f, 0.05f, 0}}));
  map->Integrate(Input({{3.05f, 0.05f, 0.05f, 0}, {3.05f, 0.06f, 0.05f, 0}, {3.05f, 0.07f, 0.05f, 0}}));
  auto e = map->ReadCell({10, 0, 0});
  ASSERT_TRUE(e);
  EXPECT_FLOAT_EQ(e->hits, 2.f);
  EXPECT_FLOAT_EQ(e->misses, 3.f);
  EXPECT_NEAR(e->reflectance_reflection, 2.f / 5.f, 1e-6);  // eq. 7.11
  // Each of the 3 rays travels ~0.2 m through the cell: R ~ 0.6 m, lambda = 2 / 0.6.
  const double lambda = 2.0 / 0.6;
  EXPECT_NEAR(e->reflectance_decay, 1.0 - std::exp(-lambda * 0.2), 2e-3);
  // Histogram: mean of scan 1 (two static hits) and scan 2 (three misses), eq. 7.10 / 7.14.
  const float eps = c.measurement.eps_miss, eh = c.measurement.eps_hit;
  const float miss_bin = 0.5f * (eps / (1 + eps)) + 0.5f * (1.f / (1 + 3 * eh));
  EXPECT_NEAR(e->reflectance_histogram, 1.f - miss_bin, 1e-5);
}

TEST(MultiClassMapTest, BreakPointResetsACellThatBecameFree) {
  MapConfig c = SmallConfig(0.2);
  c.breaks = {BreakMethod::kProbabilistic, 0.5f};
  auto map = MakeMap(c);
  const std::vector<PointXYZI> hit{{2.1f, 0.1f, 0.1f, 0}};
  const std::vector<PointXYZI> through{{4.1f, 0.1f, 0.1f, 0}};
  for (int i = 0; i < 10; ++i) map->Integrate(Input(hit));
  auto occupied = map->ReadCell({10, 0, 0});
  ASSERT_TRUE(occupied);
  EXPECT_GT(occupied->reflectance, 0.9f);
  for (int i = 0; i < 5; ++i) map->Integrate(Input(through));
  auto freed = map->ReadCell({10, 0, 0});
  ASSERT_TRUE(freed);
  EXPECT_LT(freed->reflectance, 0.1f);
  EXPECT_EQ(freed->hits, 0.f);  // data before the break is discarded
  EXPECT_EQ(map->Stats().rich_cells, 1u);  // only the new endpoint at x = 4.1 m

  // The same stream without break detection keeps all data.
  MapConfig all = c;
  all.breaks.method = BreakMethod::kNone;
  auto all_map = MakeMap(all);
  for (int i = 0; i < 10; ++i) all_map->Integrate(Input(hit));
  for (int i = 0; i < 5; ++i) all_map->Integrate(Input(through));
  auto kept = all_map->ReadCell({10, 0, 0});
  ASSERT_TRUE(kept);
  EXPECT_EQ(kept->hits, 10.f);
  EXPECT_NEAR(kept->reflectance_reflection, 10.f / 15.f, 1e-6);
}

TEST(MultiClassMapTest, BreakRecordsTheScanWhereAParkedCarArrived) {
  MapConfig c = SmallConfig(0.2);
  auto map = MakeMap(c);
  const std::vector<PointXYZI> through{{4.1f, 0.1f, 0.1f, 0}};
  const std::vector<PointXYZI> car{{2.1f, 0.1f, 0.1f, 0}};
  const std::vector<DynamicProbabilities> movable{{0.05f, 0.9f, 0.05f}};
  for (int i = 0; i < 6; ++i) map->Integrate(Input(through));
  for (int i = 0; i < 6; ++i) map->Integrate(Input(car, movable));
  auto e = map->ReadCell({10, 0, 0});
  ASSERT_TRUE(e);
  EXPECT_EQ(e->last_break_scan, 7u);
  EXPECT_EQ(e->most_likely, DynamicType::kMovable);
  EXPECT_EQ(e->misses, 0.f);
  EXPECT_GT(e->reflectance, 0.9f);
}

TEST(MultiClassMapTest, StaticOnlyModeTreatsDynamicHitsAsMisses) {
  MapConfig c = SmallConfig(0.2);
  c.mode = MapMode::kStaticOnly;
  auto map = MakeMap(c);
  const std::vector<PointXYZI> pts{{2.1f, 0.1f, 0.1f, 0}, {0.1f, 2.1f, 0.1f, 0}};
  const std::vector<DynamicProbabilities> probs{{1.f, 0.f, 0.f}, {0.f, 1.f, 0.f}};
  for (int i = 0; i < 3; ++i) map->Integrate(Input(pts, probs));
  auto stat = map->ReadCell({10, 0, 0});
  auto car = map->ReadCell({0, 10, 0});
  ASSERT_TRUE(stat && car);
  EXPECT_FLOAT_EQ(stat->reflectance, 1.f);
  EXPECT_FLOAT_EQ(car->reflectance, 0.f);
}

std::vector<PointXYZI> RandomScan(uint32_t seed, size_t n) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> u(-8.f, 8.f);
  std::vector<PointXYZI> pts(n);
  for (auto& p : pts) p = {u(rng), u(rng), u(rng) * 0.2f, 0.f};
  return pts;
}

void ExpectSameMaps(const MultiClassMap& a, const MultiClassMap& b, float length_tol) {
  const Eigen::AlignedBox3d all(Eigen::Vector3d(-20, -20, -20), Eigen::Vector3d(20, 20, 20));
  RegionFilter f;
  f.min_reflectance = -1.f;
  auto ra = a.ReadRegion(all, f), rb = b.ReadRegion(all, f);
  ASSERT_EQ(ra.size(), rb.size());
  auto key = [](const CellReading& r) { return std::tuple(r.cell.x, r.cell.y, r.cell.z); };
  auto by_key = [&](const CellReading& x, const CellReading& y) { return key(x) < key(y); };
  std::sort(ra.begin(), ra.end(), by_key);
  std::sort(rb.begin(), rb.end(), by_key);
  for (size_t i = 0; i < ra.size(); ++i) {
    ASSERT_EQ(key(ra[i]), key(rb[i]));
    EXPECT_EQ(ra[i].estimate.hits, rb[i].estimate.hits);
    EXPECT_EQ(ra[i].estimate.misses, rb[i].estimate.misses);
    EXPECT_EQ(ra[i].estimate.last_break_scan, rb[i].estimate.last_break_scan);
    EXPECT_NEAR(ra[i].estimate.reflectance, rb[i].estimate.reflectance, length_tol);
    EXPECT_NEAR(ra[i].estimate.reflectance_decay, rb[i].estimate.reflectance_decay, length_tol);
  }
}

TEST(MultiClassMapTest, ConcurrentPreparesCommittedInOrderEqualSequentialIntegration) {
  const MapConfig c = SmallConfig(0.2);
  auto seq = MakeMap(c), conc = MakeMap(c);
  std::vector<std::vector<PointXYZI>> scans;
  for (uint32_t s = 0; s < 6; ++s) scans.push_back(RandomScan(s, 3000));
  std::vector<Transform3d> poses;
  for (int s = 0; s < 6; ++s) {
    Transform3d T = Transform3d::Identity();
    T.translation() = Eigen::Vector3d(0.3 * s, -0.2 * s, 0.0);
    T.rotate(Eigen::AngleAxisd(0.1 * s, Eigen::Vector3d::UnitZ()));
    poses.push_back(T);
  }
  for (size_t s = 0; s < scans.size(); ++s) seq->Integrate(Input(scans[s], {}, poses[s]));
  // Robots trace at the same time on their own threads, then commit in scan order.
  std::vector<ScanScratch> scratch(scans.size());
  std::vector<std::thread> threads;
  for (size_t s = 0; s < scans.size(); ++s) {
    threads.emplace_back([&, s] { conc->Prepare(Input(scans[s], {}, poses[s]), scratch[s]); });
  }
  for (auto& t : threads) t.join();
  for (size_t s = 0; s < scans.size(); ++s) conc->Commit(scratch[s]);
  ExpectSameMaps(*seq, *conc, 0.f);
}

TEST(MultiClassMapTest, TwoThreadIntegrationMatchesOneThread) {
  const MapConfig c = SmallConfig(0.1);
  auto one = MakeMap(c), two = MakeMap(c);
  for (uint32_t s = 0; s < 3; ++s) {
    const auto pts = RandomScan(100 + s, 5000);
    one->Integrate(Input(pts), 1);
    two->Integrate(Input(pts), 2);
  }
  ExpectSameMaps(*one, *two, 1e-4f);
}

TEST(MultiClassMapTest, ReadersSeeWholeCellsWhileAScanIsIntegrated) {
  MapConfig config = SmallConfig(0.2);
  config.breaks.method = BreakMethod::kNone;  // hits then count committed scans exactly
  auto map = MakeMap(config);
  // Every scan ends one ray in each of 400 distinct cells, identically, so each endpoint cell
  // holds exactly as many hits as scans were applied to its block: a reader must see a whole
  // count between the scans finished before its read and those begun before it ended.
  std::vector<PointXYZI> pts;
  for (int i = 0; i < 400; ++i) {
    pts.push_back({(i % 20 - 10) * 0.2f + 0.1f, (i / 20 - 10) * 0.2f + 0.1f, 1.1f, 0.f});
  }
  const auto is_endpoint = [](const CellIndex& c) {
    return c.z == 5 && c.x >= -10 && c.x < 10 && c.y >= -10 && c.y < 10;
  };
  std::atomic<bool> done{false};
  std::atomic<int> bad{0};
  std::atomic<int> reads{0};
  std::thread reader([&] {
    const Eigen::AlignedBox3d box(Eigen::Vector3d(-3, -3, 1.0), Eigen::Vector3d(3, 3, 1.19));
    RegionFilter f;
    f.min_reflectance = -1.f;
    while (!done.load()) {
      const uint32_t before = map->scan_count();
      const auto cells = map->ReadRegion(box, f);
      const uint32_t after = map->scan_count();
      for (const CellReading& r : cells) {
        if (!is_endpoint(r.cell)) continue;
        const float sum = r.estimate.histogram[0] + r.estimate.histogram[1] +
                          r.estimate.histogram[2] + r.estimate.histogram[3];
        if (std::fabs(sum - 1.f) > 1e-3f) ++bad;
        // scan_count() moves when a commit has finished, so one commit may be in flight.
        if (r.estimate.hits < static_cast<float>(before) ||
            r.estimate.hits > static_cast<float>(after + 1) ||
            r.estimate.hits != std::floor(r.estimate.hits)) {
          ++bad;
        }
      }
      ++reads;
    }
  });
  for (int s = 0; s < 30; ++s) map->Integrate(Input(pts));
  while (reads.load() < 2) std::this_thread::yield();
  done = true;
  reader.join();
  EXPECT_EQ(bad.load(), 0);
  EXPECT_EQ(map->scan_count(), 30u);
  RegionFilter all_cells;
  all_cells.min_reflectance = -1.f;
  int endpoints = 0;
  for (const CellReading& r : map->ReadRegion(
           Eigen::AlignedBox3d(Eigen::Vector3d(-3, -3, 1.0), Eigen::Vector3d(3, 3, 1.19)), all_cells)) {
    if (!is_endpoint(r.cell)) continue;
    ++endpoints;
    EXPECT_EQ(r.estimate.hits, 30.f);
  }
  EXPECT_EQ(endpoints, 400);
}

TEST(MultiClassMapTest, RegionFilterSelectsByReflectanceTypeAndBox) {
  auto map = MakeMap(SmallConfig(0.2));
  const std::vector<PointXYZI> pts{{2.1f, 0.1f, 0.1f, 0}, {0.1f, 2.1f, 0.1f, 0}};
  const std::vector<DynamicProbabilities> probs{{1.f, 0.f, 0.f}, {0.f, 1.f, 0.f}};
  map->Integrate(Input(pts, probs));
  const Eigen::AlignedBox3d all(Eigen::Vector3d(-5, -5, -5), Eigen::Vector3d(5, 5, 5));
  RegionFilter occupied;
  EXPECT_EQ(map->ReadRegion(all, occupied).size(), 2u);
  RegionFilter movable_only;
  movable_only.type_mask = 1u << static_cast<int>(DynamicType::kMovable);
  auto m = map->ReadRegion(all, movable_only);
  ASSERT_EQ(m.size(), 1u);
  EXPECT_EQ(m[0].cell.y, 10);
  const Eigen::AlignedBox3d x_side(Eigen::Vector3d(1, -1, -1), Eigen::Vector3d(3, 1, 1));
  EXPECT_EQ(map->ReadRegion(x_side, occupied).size(), 1u);
  RegionFilter free_too;
  free_too.min_reflectance = -1.f;
  EXPECT_EQ(map->ReadRegion(all, free_too).size(), 21u);  // 2 rays of 10 cells + 2 hits, origin shared
}

// ReadRegion skips compact (miss-only) cells with one probe estimate; that is only right if every
// compact cell has the same reflectance and most likely type whatever its counts.
TEST(MultiClassMapTest, CompactCellsShareReflectanceAndTypeWhateverTheirCounts) {
  for (ReflectanceMethod method : {ReflectanceMethod::kReflection, ReflectanceMethod::kDecayRate,
                                   ReflectanceMethod::kHistogram, ReflectanceMethod::kStaticReflection}) {
    for (MapMode mode : {MapMode::kMultiClass, MapMode::kStaticOnly}) {
      MapConfig c = SmallConfig(0.2);
      c.reflectance = method;
      c.mode = mode;
      const CellEstimate probe = EstimateCompact(CompactCell{}, c);
      for (const CompactCell& cell : {CompactCell{0.1f, 1, 1}, CompactCell{3.7f, 40, 12}, CompactCell{900.f, 65534, 65534}}) {
        const CellEstimate e = EstimateCompact(cell, c);
        EXPECT_EQ(e.reflectance, probe.reflectance) << static_cast<int>(method);
        EXPECT_EQ(e.most_likely, probe.most_likely) << static_cast<int>(method);
      }
    }
  }
}

// Every cell of `map` in `box` that passes `f`, found by estimating every cell of every block, in
// block then local index order.
std::vector<std::tuple<int32_t, int32_t, int32_t>> FilterEveryCell(const MultiClassMap& map, const Eigen::AlignedBox3d& box,
                                                                   const RegionFilter& f) {
  const CellIndex lo = map.CellOfPoint(box.min()), hi = map.CellOfPoint(box.max());
  std::vector<std::tuple<int32_t, int32_t, int32_t>> out;
  EXPECT_TRUE(map.ForEachBlock([&](const Block& b) {
    b.ForEachCell(map.config(), [&](uint32_t local, const CellEstimate& e) {
      const CellIndex ci = CellOfLocal(b.coord(), local);
      if (ci.x < lo.x || ci.x > hi.x || ci.y < lo.y || ci.y > hi.y || ci.z < lo.z || ci.z > hi.z) return;
      if (f.hits_only && !(e.hits > 0.f)) return;
      if (e.reflectance < f.min_reflectance || ((f.type_mask >> static_cast<int>(e.most_likely)) & 1u) == 0) return;
      out.push_back({ci.x, ci.y, ci.z});
    });
  }).ok());
  return out;
}

size_t RichCellsOf(const MultiClassMap& map) {
  size_t n = 0;
  EXPECT_TRUE(map.ForEachBlock([&](const Block& b) { n += b.rich_cells(); }).ok());
  return n;
}

// The region read (which skips compact cells and box checks where it can, and filters rich cells
// by the keys each block keeps of them) equals filtering every cell of every block by hand: on
// random scans with random types, for boxes cutting blocks, with every reflectance method and in
// static-only mode; after scans that turn cells rich, after scans that see through them (breaks
// turn many back to compact), after new hits among those, and on a copy restored from the
// encoded blocks. Within a block the cells come in local index order.
TEST(MultiClassMapTest, RegionReadEqualsFilteringEveryCell) {
  std::mt19937 rng(7);
  std::uniform_real_distribution<float> coord(-8.f, 8.f), unit(0.f, 1.f);
  const auto random_scan = [&](std::vector<PointXYZI>* pts, std::vector<DynamicProbabilities>* probs, float scale) {
    pts->clear();
    probs->clear();
    for (int i = 0; i < 3000; ++i) {
      pts->push_back({coord(rng) * scale, coord(rng) * scale, coord(rng) * 0.2f, 0.f});
      const float a = unit(rng), b = unit(rng) * (1.f - a);
      probs->push_back({a, b, 1.f - a - b});
    }
  };
  struct Mode {
    ReflectanceMethod method;
    MapMode mode;
  };
  const std::vector<Mode> modes = {{ReflectanceMethod::kReflection, MapMode::kMultiClass},
                                   {ReflectanceMethod::kHistogram, MapMode::kMultiClass},
                                   {ReflectanceMethod::kDecayRate, MapMode::kMultiClass},
                                   {ReflectanceMethod::kStaticReflection, MapMode::kMultiClass},
                                   {ReflectanceMethod::kHistogram, MapMode::kStaticOnly}};
  const Eigen::AlignedBox3d box(Eigen::Vector3d(-3.33, -5.05, -0.71), Eigen::Vector3d(4.17, 2.93, 0.87));
  for (const Mode& m : modes) {
    SCOPED_TRACE("method " + std::to_string(static_cast<int>(m.method)) + " mode " +
                 std::to_string(static_cast<int>(m.mode)));
    MapConfig c = SmallConfig(0.2);
    c.reflectance = m.method;
    c.mode = m.mode;
    auto map = MakeMap(c);
    const auto check = [&](const MultiClassMap& checked, const char* stage) {
      SCOPED_TRACE(stage);
      for (float min_reflectance : {-1.f, 0.f, 0.3f, 0.5f, 0.9f}) {
        for (uint8_t mask : {uint8_t{0b111}, uint8_t{0b010}, uint8_t{0b101}}) {
          for (bool hits_only : {false, true}) {
            RegionFilter f;
            f.min_reflectance = min_reflectance;
            f.type_mask = mask;
            f.hits_only = hits_only;
            const auto expected = FilterEveryCell(checked, box, f);
            std::vector<std::tuple<int32_t, int32_t, int32_t>> got;
            std::vector<uint32_t> locals;  // per block in read order: increasing
            BlockCoord last_block{INT32_MIN, INT32_MIN, INT32_MIN};
            for (const CellReading& r : checked.ReadRegion(box, f)) {
              got.push_back({r.cell.x, r.cell.y, r.cell.z});
              const BlockCoord bc = BlockOfCell(r.cell);
              if (!(bc == last_block)) locals.clear();
              last_block = bc;
              locals.push_back(LocalIndex(r.cell));
              if (locals.size() >= 2) {
                EXPECT_LT(locals[locals.size() - 2], locals.back());
              }
            }
            using Set = std::set<std::tuple<int32_t, int32_t, int32_t>>;
            EXPECT_EQ(Set(got.begin(), got.end()), Set(expected.begin(), expected.end()))
                << "min " << min_reflectance << " mask " << int{mask} << " hits_only " << hits_only;
            EXPECT_EQ(got.size(), expected.size());
            if (min_reflectance < 0.f && mask == 0b111 && !hits_only) {
              EXPECT_GT(expected.size(), 1000u);  // the random scans reach into the box
            }
          }
        }
      }
    };
    std::vector<PointXYZI> pts;
    std::vector<DynamicProbabilities> probs;
    for (int s = 0; s < 4; ++s) {
      random_scan(&pts, &probs, 1.f);
      Transform3d T = Transform3d::Identity();
      T.translation() = Eigen::Vector3d(0.3 * s, -0.2 * s, 0.05);
      map->Integrate(Input(pts, probs, T));
    }
    check(*map, "after hits");
    const size_t rich_after_hits = RichCellsOf(*map);
    // Rays past the cube (clipped at max range) see through the cells hit before.
    for (int s = 0; s < 12; ++s) {
      random_scan(&pts, &probs, 4.f);
      map->Integrate(Input(pts, probs));
    }
    check(*map, "after seeing through");
    if (m.mode == MapMode::kMultiClass) {
      EXPECT_LT(RichCellsOf(*map), rich_after_hits);  // breaks turned rich cells compact again
    }
    random_scan(&pts, &probs, 1.f);
    map->Integrate(Input(pts, probs));
    check(*map, "after new hits");
    auto restored = MakeMap(c);
    EXPECT_TRUE(map->ForEachBlock([&](const Block& b) {
      EXPECT_TRUE(restored->RestoreBlock(b.coord(), EncodeBlock(b)).ok());
    }).ok());
    check(*restored, "restored from the encoded blocks");
  }
}

}  // namespace
}  // namespace mapserver::mapping
