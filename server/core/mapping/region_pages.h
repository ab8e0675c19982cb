// Region reads in bounded pages: the cells of a box at a level of detail, filtered, at most
// `max_cells` per page, with a cursor to continue, so that no answer and no request's memory
// grows with the box or the map (a box of +-1e9 m reads one page's worth of blocks at a time).
//
// Order (stable across pages): units in (z, y, x) order of their coordinates, and inside a unit
// the output cells in (z, y, x) order. A unit is a block, or at lod > kBlockShift the extent of
// one merged cell (2^lod cells per axis), so a merged cell never spans two units.
// Semantics: a full-resolution cell takes part when its centre lies in [min_m, max_m] (corners
// included) and it passes the filter; at lod k > 0 the passing cells are grouped by
// (i, j, k) >> k; a group becomes one cell at the group's centre with the maximum reflectance,
// the latest break scan and the sum of the type probabilities renormalised to 1.
// A block changed between two pages is read as it is when its page is read.
// Thread-safety: reads the map like ReadRegion (block locks shared, one block at a time).
#pragma once

#include <Eigen/Core>
#include <cstddef>
#include <cstdint>
#include <optional>
#include <vector>

#include "common/dynamic_probabilities.h"
#include "server/core/mapping/multi_class_map.h"

namespace mapserver::mapping {

inline constexpr uint32_t kMaxRegionLod = 8;

// Where a page ends: the first output cell not yet returned is the `skip`-th of `unit`.
struct RegionCursor {
  BlockCoord unit;
  uint32_t skip = 0;
  bool operator==(const RegionCursor&) const = default;
};

struct RegionPageRequest {
  Eigen::Vector3d min_m = Eigen::Vector3d::Zero();
  Eigen::Vector3d max_m = Eigen::Vector3d::Zero();
  uint32_t lod = 0;  // <= kMaxRegionLod
  RegionFilter filter;
  size_t max_cells = 0;  // >= 1
  std::optional<RegionCursor> after;  // nullopt: from the start
};

struct RegionCell {
  Eigen::Vector3f center_m = Eigen::Vector3f::Zero();
  float reflectance = 0.f;
  DynamicProbabilities types;
  uint32_t last_break_scan = 0;
};

struct RegionPage {
  std::vector<RegionCell> cells;
  std::optional<RegionCursor> next;  // set when cells follow this page
};

// One page of the region (see the file comment). The box is clamped to the map's key range.
RegionPage ReadRegionPage(const MultiClassMap& map, const RegionPageRequest& request);

}  // namespace mapserver::mapping
