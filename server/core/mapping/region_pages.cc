#include "server/core/mapping/region_pages.h"

#include <algorithm>
#include <array>
#include <map>
#include <tuple>

namespace mapserver::mapping {
namespace {

using OrderKey = std::tuple<int32_t, int32_t, int32_t>;  // (z, y, x)

OrderKey KeyOf(const BlockCoord& b) { return {b.z, b.y, b.x}; }

struct MergedCell {
  float reflectance = 0.f;
  std::array<double, 3> type_sums{};
  uint32_t last_break_scan = 0;
};

bool CenterInside(const Eigen::Vector3f& center, const Eigen::Vector3d& min, const Eigen::Vector3d& max) {
  const Eigen::Vector3d c = center.cast<double>();
  return (c.array() >= min.array()).all() && (c.array() <= max.array()).all();
}

RegionCell CellOf(const CellReading& r) {
  return {r.center_m, r.estimate.reflectance, r.estimate.types, r.estimate.last_break_scan};
}

// The output cells of one unit (its blocks sorted in (z, y, x) order), in (z, y, x) order.
std::vector<RegionCell> ReadUnit(const MultiClassMap& map, const std::vector<BlockCoord>& blocks,
                                 const RegionPageRequest& q, const CellIndex& lo, const CellIndex& hi) {
  std::vector<RegionCell> out;
  if (q.lod == 0) {
    // A unit is one block; its cells come in (z, y, x) order.
    for (const BlockCoord& b : blocks) {
      map.ReadBlockCells(b, lo, hi, q.filter, [&](const CellReading& r) {
        if (CenterInside(r.center_m, q.min_m, q.max_m)) out.push_back(CellOf(r));
      });
    }
    return out;
  }
  const int shift = static_cast<int>(q.lod);
  std::map<OrderKey, MergedCell> groups;
  for (const BlockCoord& b : blocks) {
    map.ReadBlockCells(b, lo, hi, q.filter, [&](const CellReading& r) {
      if (!CenterInside(r.center_m, q.min_m, q.max_m)) return;
      MergedCell& group = groups[{r.cell.z >> shift, r.cell.y >> shift, r.cell.x >> shift}];
      group.reflectance = std::max(group.reflectance, r.estimate.reflectance);
      group.type_sums[0] += static_cast<double>(r.estimate.types.p_static);
      group.type_sums[1] += static_cast<double>(r.estimate.types.p_movable);
      group.type_sums[2] += static_cast<double>(r.estimate.types.p_moving);
      group.last_break_scan = std::max(group.last_break_scan, r.estimate.last_break_scan);
    });
  }
  const double edge_m = map.config().voxel_size_m * static_cast<double>(1u << q.lod);
  out.reserve(groups.size());
  for (const auto& [key, group] : groups) {
    const auto& [gz, gy, gx] = key;
    RegionCell cell;
    cell.center_m = Eigen::Vector3f(static_cast<float>((gx + 0.5) * edge_m), static_cast<float>((gy + 0.5) * edge_m),
                                    static_cast<float>((gz + 0.5) * edge_m));
    cell.reflectance = group.reflectance;
    const double total = group.type_sums[0] + group.type_sums[1] + group.type_sums[2];
    if (total > 0.0) {
      cell.types.p_static = static_cast<float>(group.type_sums[0] / total);
      cell.types.p_movable = static_cast<float>(group.type_sums[1] / total);
      cell.types.p_moving = static_cast<float>(group.type_sums[2] / total);
    }
    cell.last_break_scan = group.last_break_scan;
    out.push_back(cell);
  }
  return out;
}

}  // namespace

RegionPage ReadRegionPage(const MultiClassMap& map, const RegionPageRequest& q) {
  RegionPage page;
  if (q.max_cells == 0 || q.lod > kMaxRegionLod) return page;
  // The map holds no cell outside the block key range; clamping keeps cell indices in int32.
  const double voxel_m = map.config().voxel_size_m;
  const double limit_m = static_cast<double>(kBlockKeyOffset) * kBlockSide * voxel_m;
  const Eigen::Vector3d lower = Eigen::Vector3d::Constant(-limit_m);
  const Eigen::Vector3d upper = Eigen::Vector3d::Constant(limit_m - voxel_m);
  const Eigen::Vector3d lo_m = q.min_m.cwiseMax(lower).cwiseMin(upper);
  const Eigen::Vector3d hi_m = q.max_m.cwiseMax(lower).cwiseMin(upper);
  if ((lo_m.array() > hi_m.array()).any()) return page;
  const CellIndex lo = map.CellOfPoint(lo_m), hi = map.CellOfPoint(hi_m);

  const int unit_shift = std::max(0, static_cast<int>(q.lod) - kBlockShift);
  const auto unit_of = [unit_shift](const BlockCoord& b) {
    return BlockCoord{b.x >> unit_shift, b.y >> unit_shift, b.z >> unit_shift};
  };
  std::vector<BlockCoord> blocks = map.BlocksOverlapping(lo, hi);
  if (q.after) {
    const OrderKey start = KeyOf(q.after->unit);
    std::erase_if(blocks, [&](const BlockCoord& b) { return KeyOf(unit_of(b)) < start; });
  }
  std::sort(blocks.begin(), blocks.end(), [&](const BlockCoord& a, const BlockCoord& b) {
    return std::make_pair(KeyOf(unit_of(a)), KeyOf(a)) < std::make_pair(KeyOf(unit_of(b)), KeyOf(b));
  });
  page.cells.reserve(std::min<size_t>(q.max_cells, 1 << 16));
  size_t begin = 0, ahead = 0;
  std::vector<BlockCoord> unit_blocks;
  while (begin < blocks.size()) {
    map.ReadAhead(blocks, begin, ahead);
    const BlockCoord unit = unit_of(blocks[begin]);
    size_t end = begin;
    unit_blocks.clear();
    while (end < blocks.size() && unit_of(blocks[end]) == unit) unit_blocks.push_back(blocks[end++]);
    const std::vector<RegionCell> cells = ReadUnit(map, unit_blocks, q, lo, hi);
    const uint32_t skip = q.after && q.after->unit == unit ? q.after->skip : 0;
    for (size_t k = skip; k < cells.size(); ++k) {
      if (page.cells.size() == q.max_cells) {
        page.next = RegionCursor{unit, static_cast<uint32_t>(k)};
        return page;
      }
      page.cells.push_back(cells[k]);
    }
    begin = end;
  }
  return page;
}

}  // namespace mapserver::mapping
