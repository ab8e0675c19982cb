#include "server/core/mapping/scan_scratch.h"

#include <gtest/gtest.h>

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

std::map<Key, Expected> FromScratch(const ScanScratch& s) {
  std::map<Key, Expected> out;
  for (size_t i = 0; i < s.block_count(); ++i) {
    const BlockCoord b = s.CoordOfBlock(i);
    const ScanBlockUpdate u = s.UpdateOfBlock(i);
    for (uint32_t l = 0; l < static_cast<uint32_t>(kBlockCells); ++l) {
      if (((u.touched[l >> 6] >> (l & 63)) & 1u) == 0) continue;
      const CellIndex c = CellOfLocal(b, l);
      const ScanCellUpdate cu = u.CellUpdate(l);
      out[{c.x, c.y, c.z}] = {static_cast<float>(cu.acc.misses), cu.length_m, cu.acc.hits};
    }
  }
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

}  // namespace
}  // namespace mapserver::mapping
