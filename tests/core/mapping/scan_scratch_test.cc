#include "server/core/mapping/scan_scratch.h"

#include <gtest/gtest.h>

#include <cmath>
#include <map>
#include <random>
#include <tuple>

#include "server/core/geometry/ray_tracer.h"

namespace mapserver::mapping {
namespace {

using Key = std::tuple<int32_t, int32_t, int32_t>;
struct Expected {
  float misses = 0.f;
  double length_m = 0.0;
  uint32_t hits = 0;
};

// The per-cell misses, lengths and hits of a scan computed ray by ray with the reference
// tracer geometry::TraceRay (zero-length visits past the first cell are edge/corner touches).
std::map<Key, Expected> Reference(const MapConfig& c, const std::vector<PointXYZI>& pts,
                                  const Transform3d& T) {
  std::map<Key, Expected> out;
  const Eigen::Vector3d o = T.translation();
  for (const PointXYZI& p : pts) {
    Eigen::Vector3d d(p.x, p.y, p.z);
    const double r = d.norm();
    if (r < c.min_range_m) continue;
    const bool hit = r <= c.max_range_m;
    const Eigen::Vector3d end = hit ? T * d : o + T.linear() * d * (c.max_range_m / r);
    const auto cells = geometry::TraceRayCells(o, end, c.voxel_size_m);
    for (size_t i = 0; i < cells.size(); ++i) {
      const auto& tc = cells[i];
      Expected& e = out[{tc.cell.x, tc.cell.y, tc.cell.z}];
      if (i + 1 == cells.size() && hit) {
        e.hits += 1;
        continue;
      }
      if (i > 0 && i + 1 < cells.size() && tc.length_m <= 1e-9 * c.voxel_size_m) continue;
      e.misses += 1.f;
      e.length_m += tc.length_m;
    }
  }
  return out;
}

// Calls f(key, update, local) for every cell of every block the scratch touched.
template <typename F>
void ForEachScratchCell(const ScanScratch& s, F&& f) {
  for (size_t i = 0; i < s.block_count(); ++i) {
    const BlockCoord b = s.CoordOfBlock(i);
    const ScanBlockUpdate u = s.UpdateOfBlock(i);
    for (uint32_t l = 0; l < static_cast<uint32_t>(kBlockCells); ++l) {
      const CellIndex c = CellOfLocal(b, l);
      f(Key{c.x, c.y, c.z}, u, l);
    }
  }
}

std::map<Key, Expected> FromScratch(const ScanScratch& s) {
  std::map<Key, Expected> out;
  ForEachScratchCell(s, [&](const Key& key, const ScanBlockUpdate& u, uint32_t l) {
    if (((u.touched[l >> 6] >> (l & 63)) & 1u) == 0) return;
    const ScanCellUpdate cu = u.CellUpdate(l);
    out[key] = {static_cast<float>(cu.acc.misses), cu.length_m, cu.acc.hits};
  });
  return out;
}

void ExpectEqual(const std::map<Key, Expected>& ref, const std::map<Key, Expected>& got) {
  ASSERT_EQ(ref.size(), got.size());
  auto it = got.begin();
  for (const auto& [key, e] : ref) {
    ASSERT_EQ(key, it->first);
    EXPECT_EQ(e.misses, it->second.misses);
    EXPECT_EQ(e.hits, it->second.hits);
    EXPECT_NEAR(e.length_m, it->second.length_m, 1e-4 + 1e-5 * e.length_m);
    ++it;
  }
}

TEST(ScanScratchTest, FastTraversalEqualsReferenceTracerOnRandomScans) {
  std::mt19937 rng(42);
  std::uniform_real_distribution<float> u(-30.f, 30.f);
  for (double voxel : {0.1, 0.2, 0.37}) {
    MapConfig c;
    c.voxel_size_m = voxel;
    c.max_range_m = 35.0;
    std::vector<PointXYZI> pts(3000);
    for (auto& p : pts) p = {u(rng), u(rng), u(rng) * 0.1f, 0.f};
    Transform3d T = Transform3d::Identity();
    T.translation() = Eigen::Vector3d(-12.31, 7.77, 1.93);  // negative coordinates included
    T.rotate(Eigen::AngleAxisd(0.7, Eigen::Vector3d(0.2, 0.1, 1.0).normalized()));
    ScanInput in;
    in.points_sensor = pts;
    in.T_map_sensor = T;
    ScanScratch one;
    TraceScan(c, in, one);
    ExpectEqual(Reference(c, pts, T), FromScratch(one));
    EXPECT_EQ(one.counts().rays, pts.size());
  }
}

TEST(ScanScratchTest, RaysThroughCellCornersCountOnlyCellsWithLength) {
  MapConfig c;
  c.voxel_size_m = 0.1;
  // Diagonals through exact corners from an origin on a corner-aligned point.
  std::vector<PointXYZI> pts{{0.95f, 0.95f, 0.95f, 0}, {-0.55f, 0.55f, 0.f, 0}, {0.f, 0.f, 2.05f, 0}};
  ScanInput in;
  in.points_sensor = pts;
  in.T_map_sensor.translation() = Eigen::Vector3d(0.05, 0.05, 0.05);
  ScanScratch s;
  TraceScan(c, in, s);
  ExpectEqual(Reference(c, pts, in.T_map_sensor), FromScratch(s));
}

TEST(ScanScratchTest, ParallelTracingEqualsSequential) {
  std::mt19937 rng(7);
  std::uniform_real_distribution<float> u(-20.f, 20.f);
  MapConfig c;
  std::vector<PointXYZI> pts(5000);
  for (auto& p : pts) p = {u(rng), u(rng), u(rng) * 0.2f, 0.f};
  ScanInput in;
  in.points_sensor = pts;
  ScanScratch one;
  TraceScan(c, in, one);
  std::vector<ScanScratch> two(2);
  TraceScanParallel(c, in, two);
  ExpectEqual(FromScratch(one), FromScratch(two[0]));
  EXPECT_EQ(two[0].counts().rays, one.counts().rays);
  EXPECT_EQ(two[0].counts().steps, one.counts().steps);
}


// ---------------------------------------------------------------------------------------------
// RayTracing::kEndCell

MapConfig EndCellConfig(double voxel = 0.2) {
  MapConfig c;
  c.voxel_size_m = voxel;
  c.ray_tracing = RayTracing::kEndCell;
  return c;
}

struct HitSums {
  uint32_t hits = 0;
  float sum_p[3] = {0.f, 0.f, 0.f};
};

std::map<Key, HitSums> HitsOf(const ScanScratch& s) {
  std::map<Key, HitSums> out;
  ForEachScratchCell(s, [&](const Key& key, const ScanBlockUpdate& u, uint32_t l) {
    if (u.hit_slot[l] == ScanBlockUpdate::kNoHit) return;
    const ScanAccumulator& a = u.hits[u.hit_slot[l]];
    out[key] = {a.hits, {a.sum_p[0], a.sum_p[1], a.sum_p[2]}};
  });
  return out;
}

std::vector<DynamicProbabilities> RandomProbabilities(size_t n, std::mt19937& rng) {
  std::uniform_real_distribution<float> u(0.f, 1.f);
  std::vector<DynamicProbabilities> p(n);
  for (auto& q : p) q = DynamicProbabilities::Normalized(u(rng), u(rng), u(rng));
  return p;
}

TEST(ScanScratchTest, EndCellBundlesOfOneRayAreTracedExactly) {
  // Points on a coarse lattice: no two end in one cell, so every bundle is one ray.
  std::vector<PointXYZI> pts;
  for (int i = -6; i <= 6; ++i) {
    for (int j = -6; j <= 6; ++j) pts.push_back({2.1f * i + 0.03f, 2.3f * j - 0.07f, 0.37f * (i % 3), 0.f});
  }
  pts.push_back({90.f, 1.f, 0.f, 0.f});  // beyond max range: clipped, misses only
  ScanInput in;
  in.points_sensor = pts;
  in.T_map_sensor.translation() = Eigen::Vector3d(0.11, -0.23, 1.7);
  const MapConfig c = EndCellConfig();
  ScanScratch s;
  TraceScan(c, in, s);
  EXPECT_EQ(s.counts().traced, s.counts().rays);
  ExpectEqual(Reference(c, pts, in.T_map_sensor), FromScratch(s));
}

TEST(ScanScratchTest, EndCellBundleIsTracedOnceToTheMeanWithEveryRayCounted) {
  // Five hits in cell (40, 2, 0) of 0.2 m and two rays clipped at max range 20 m in one cell.
  const std::vector<PointXYZI> pts{{8.01f, 0.41f, 0.05f, 0.f}, {8.19f, 0.43f, 0.11f, 0.f}, {8.05f, 0.59f, 0.19f, 0.f},
                                   {8.11f, 0.47f, 0.02f, 0.f}, {8.17f, 0.55f, 0.15f, 0.f},
                                   {30.f, 0.01f, 0.01f, 0.f}, {30.f, 0.02f, 0.02f, 0.f}};
  std::mt19937 rng(3);
  const std::vector<DynamicProbabilities> probs = RandomProbabilities(pts.size(), rng);
  MapConfig c = EndCellConfig();
  c.max_range_m = 20.0;
  ScanInput in;
  in.points_sensor = pts;
  in.probabilities = probs;
  ScanScratch s;
  TraceScan(c, in, s);
  EXPECT_EQ(s.counts().rays, 7u);
  EXPECT_EQ(s.counts().traced, 2u);

  // Reference: one ray to the mean of the hits, one to the mean of the clipped ends, each cell's
  // misses and lengths times the bundle's size; the hits point by point.
  Eigen::Vector3d mean_hit = Eigen::Vector3d::Zero(), mean_clip = Eigen::Vector3d::Zero();
  for (size_t i = 0; i < 5; ++i) mean_hit += Eigen::Vector3d(pts[i].x, pts[i].y, pts[i].z) / 5.0;
  for (size_t i = 5; i < 7; ++i) {
    const Eigen::Vector3d d(pts[i].x, pts[i].y, pts[i].z);
    mean_clip += d * (c.max_range_m / d.norm()) / 2.0;
  }
  std::map<Key, Expected> ref;
  for (const auto& [end, n, hit] : {std::tuple{mean_hit, 5, true}, std::tuple{mean_clip, 2, false}}) {
    std::vector<PointXYZI> one{{static_cast<float>(end.x()), static_cast<float>(end.y()), static_cast<float>(end.z()), 0.f}};
    MapConfig every = c;
    every.ray_tracing = RayTracing::kEveryRay;
    every.max_range_m = hit ? 20.0 : end.norm() - 1e-6;  // the clipped ray ends at its mean end
    ScanScratch single;
    ScanInput in1;
    in1.points_sensor = one;
    TraceScan(every, in1, single);
    for (auto [key, e] : FromScratch(single)) {
      Expected& r = ref[key];
      r.misses += e.misses * static_cast<float>(n);
      r.length_m += e.length_m * n;
      r.hits += e.hits * static_cast<uint32_t>(n);
    }
  }
  ExpectEqual(ref, FromScratch(s));

  const std::map<Key, HitSums> hits = HitsOf(s);
  ASSERT_EQ(hits.size(), 1u);
  const HitSums& h = hits.begin()->second;
  EXPECT_EQ(hits.begin()->first, (Key{40, 2, 0}));
  EXPECT_EQ(h.hits, 5u);
  float expect_static = 0.f;
  for (size_t i = 0; i < 5; ++i) expect_static += probs[i].p_static;
  EXPECT_EQ(h.sum_p[0], expect_static);  // same points, same order: bit for bit
}

TEST(ScanScratchTest, EndCellKeepsEveryHitAndItsProbabilitiesOnARealisticScan) {
  // A dense synthetic ring scan (labelled synthetic): many rays share end cells near the sensor.
  std::vector<PointXYZI> pts;
  for (int ring = 0; ring < 32; ++ring) {
    const double elev = -0.4 + 0.012 * ring;
    for (int a = 0; a < 1500; ++a) {
      const double az = 2.0 * M_PI * a / 1500.0;
      const double r = std::min(60.0, 1.7 / std::max(0.02, -std::sin(elev))) * (1.0 + 0.1 * std::sin(7.0 * az));
      pts.push_back({static_cast<float>(r * std::cos(elev) * std::cos(az)), static_cast<float>(r * std::cos(elev) * std::sin(az)),
                     static_cast<float>(r * std::sin(elev)), 0.f});
    }
  }
  std::mt19937 rng(11);
  const std::vector<DynamicProbabilities> probs = RandomProbabilities(pts.size(), rng);
  ScanInput in;
  in.points_sensor = pts;
  in.probabilities = probs;
  in.T_map_sensor.translation() = Eigen::Vector3d(3.3, -1.1, 1.73);
  MapConfig every;
  ScanScratch exact;
  TraceScan(every, in, exact);
  ScanScratch bundled;
  TraceScan(EndCellConfig(), in, bundled);
  EXPECT_EQ(bundled.counts().rays, exact.counts().rays);
  EXPECT_LT(bundled.counts().traced, exact.counts().rays / 2);
  EXPECT_LT(bundled.counts().steps, exact.counts().steps * 3 / 4);

  // Hits: the same cells, counts and probability sums (members in point order).
  const auto hits_exact = HitsOf(exact), hits_bundled = HitsOf(bundled);
  ASSERT_EQ(hits_exact.size(), hits_bundled.size());
  for (const auto& [key, h] : hits_exact) {
    const auto it = hits_bundled.find(key);
    ASSERT_NE(it, hits_bundled.end());
    EXPECT_EQ(h.hits, it->second.hits);
    for (int k = 0; k < 3; ++k) EXPECT_EQ(h.sum_p[k], it->second.sum_p[k]);
  }
  // Misses: every bundle's rays enter its path, so the start cell (the sensor's) counts them all.
  const Eigen::Vector3d o = in.T_map_sensor.translation() / 0.2;
  const Key origin{static_cast<int32_t>(std::floor(o.x())), static_cast<int32_t>(std::floor(o.y())),
                   static_cast<int32_t>(std::floor(o.z()))};
  EXPECT_EQ(FromScratch(bundled).at(origin).misses, FromScratch(exact).at(origin).misses);

  std::vector<ScanScratch> two(2);
  TraceScanParallel(EndCellConfig(), in, two);
  ExpectEqual(FromScratch(bundled), FromScratch(two[0]));
  EXPECT_EQ(two[0].counts().traced, bundled.counts().traced);
}

TEST(ScanScratchTest, RayTracingNamesRoundTrip) {
  for (RayTracing t : {RayTracing::kEveryRay, RayTracing::kEndCell}) {
    EXPECT_EQ(*ParseRayTracing(RayTracingName(t)), t);
  }
  const auto bad = ParseRayTracing("bundled");
  ASSERT_FALSE(bad.ok());
  EXPECT_NE(bad.status().message().find("ray_tracing"), std::string::npos);
}

}  // namespace
}  // namespace mapserver::mapping
