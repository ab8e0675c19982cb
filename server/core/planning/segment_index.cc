#include "server/core/planning/segment_index.h"

#include <algorithm>
#include <cmath>
#include <limits>

namespace mapserver::planning {

double ClosestParameterOnSegment(const Eigen::Vector2d& a, const Eigen::Vector2d& b, const Eigen::Vector2d& p) {
  const Eigen::Vector2d ab = b - a;
  const double len2 = ab.squaredNorm();
  if (len2 <= 0.0) return 0.0;
  return std::clamp((p - a).dot(ab) / len2, 0.0, 1.0);
}

SegmentIndex::SegmentIndex(const RoadGraph& graph, uint8_t layer_mask, double cell_size_m)
    : graph_(&graph), cell_size_m_(cell_size_m > 0.0 ? cell_size_m : 1.0) {
  Eigen::Vector2d lo = Eigen::Vector2d::Constant(std::numeric_limits<double>::infinity());
  Eigen::Vector2d hi = -lo;
  for (uint32_t e = 0; e < graph.edges.size(); ++e) {
    const RoadEdge& edge = graph.edges[e];
    if ((edge.layers & layer_mask) == 0 || edge.shape_map.size() < 2) continue;
    double offset_m = 0.0;
    for (uint32_t s = 0; s + 1 < edge.shape_map.size(); ++s) {
      segments_.push_back({e, s, offset_m});
      offset_m += (edge.shape_map[s + 1] - edge.shape_map[s]).norm();
    }
    for (const Eigen::Vector2d& p : edge.shape_map) {
      lo = lo.cwiseMin(p);
      hi = hi.cwiseMax(p);
    }
  }
  if (segments_.empty()) return;
  origin_map_ = lo;
  // A network spanning a country must not make a grid of billions of empty cells: coarsen the
  // grid until it has at most a few cells per segment.
  const Eigen::Vector2d extent = hi - lo;
  const double max_cells = std::max(4096.0, 4.0 * static_cast<double>(segments_.size()));
  while ((std::floor(extent.x() / cell_size_m_) + 1.0) * (std::floor(extent.y() / cell_size_m_) + 1.0) > max_cells) {
    cell_size_m_ *= 2.0;
  }
  nx_ = static_cast<int>(std::floor(extent.x() / cell_size_m_)) + 1;
  ny_ = static_cast<int>(std::floor(extent.y() / cell_size_m_)) + 1;

  // Two passes (count, then fill) over the cells each segment's bounding box covers.
  const auto for_each_cell = [&](const Segment& seg, auto&& fn) {
    const RoadEdge& edge = graph.edges[seg.edge];
    const Eigen::Vector2d a = edge.shape_map[seg.index] - origin_map_;
    const Eigen::Vector2d b = edge.shape_map[seg.index + 1] - origin_map_;
    const int x0 = std::clamp(static_cast<int>(std::floor(std::min(a.x(), b.x()) / cell_size_m_)), 0, nx_ - 1);
    const int x1 = std::clamp(static_cast<int>(std::floor(std::max(a.x(), b.x()) / cell_size_m_)), 0, nx_ - 1);
    const int y0 = std::clamp(static_cast<int>(std::floor(std::min(a.y(), b.y()) / cell_size_m_)), 0, ny_ - 1);
    const int y1 = std::clamp(static_cast<int>(std::floor(std::max(a.y(), b.y()) / cell_size_m_)), 0, ny_ - 1);
    for (int cy = y0; cy <= y1; ++cy) {
      for (int cx = x0; cx <= x1; ++cx) fn(CellIndex(cx, cy));
    }
  };
  const size_t num_cells = static_cast<size_t>(nx_) * static_cast<size_t>(ny_);
  cell_start_.assign(num_cells + 1, 0);
  for (const Segment& seg : segments_) for_each_cell(seg, [&](int64_t c) { ++cell_start_[static_cast<size_t>(c) + 1]; });
  for (size_t c = 0; c < num_cells; ++c) cell_start_[c + 1] += cell_start_[c];
  cell_items_.resize(cell_start_[num_cells]);
  std::vector<uint32_t> fill(cell_start_.begin(), cell_start_.end() - 1);
  for (uint32_t i = 0; i < segments_.size(); ++i) {
    for_each_cell(segments_[i], [&](int64_t c) { cell_items_[fill[static_cast<size_t>(c)]++] = i; });
  }
}

std::optional<RoadProjection> SegmentIndex::Closest(const Eigen::Vector2d& query_map) const {
  if (segments_.empty() || !query_map.allFinite()) return std::nullopt;
  const Eigen::Vector2d q = query_map - origin_map_;
  // The query's cell, possibly outside the grid; clamp to a range that cannot overflow int.
  const double lim = 1e9;
  const int64_t qx = static_cast<int64_t>(std::floor(std::clamp(q.x() / cell_size_m_, -lim, lim)));
  const int64_t qy = static_cast<int64_t>(std::floor(std::clamp(q.y() / cell_size_m_, -lim, lim)));
  // Chebyshev distance from the query cell to the grid: the first ring that meets it.
  const int64_t dx = qx < 0 ? -qx : (qx >= nx_ ? qx - (nx_ - 1) : 0);
  const int64_t dy = qy < 0 ? -qy : (qy >= ny_ ? qy - (ny_ - 1) : 0);
  const int64_t first_ring = std::max(dx, dy);
  // Last ring that still meets the grid.
  const int64_t last_ring = std::max({qx, nx_ - 1 - qx, qy, ny_ - 1 - qy});

  double best_d2 = std::numeric_limits<double>::infinity();
  RoadProjection best;
  uint32_t best_item = std::numeric_limits<uint32_t>::max();
  const auto visit = [&](int64_t cx, int64_t cy) {
    const size_t c = static_cast<size_t>(CellIndex(static_cast<int>(cx), static_cast<int>(cy)));
    for (uint32_t k = cell_start_[c]; k < cell_start_[c + 1]; ++k) {
      const uint32_t item = cell_items_[k];
      const Segment& seg = segments_[item];
      const RoadEdge& edge = graph_->edges[seg.edge];
      const Eigen::Vector2d& a = edge.shape_map[seg.index];
      const Eigen::Vector2d& b = edge.shape_map[seg.index + 1];
      const double t = ClosestParameterOnSegment(a, b, query_map);
      const Eigen::Vector2d p = a + t * (b - a);
      const double d2 = (p - query_map).squaredNorm();
      // Segment items are numbered in (edge, segment) order, so the lowest item wins ties.
      if (d2 < best_d2 || (d2 == best_d2 && item < best_item)) {
        best_d2 = d2;
        best_item = item;
        best.edge = seg.edge;
        best.segment = seg.index;
        best.t = t;
        best.point_map = p;
        best.offset_along_edge_m = seg.offset_m + t * (b - a).norm();
      }
    }
  };
  for (int64_t r = first_ring; r <= last_ring; ++r) {
    // Every cell of ring r + 1 or beyond is at least r cells away from the query's cell; the
    // query lies inside its cell, so at least r * cell_size_m_ metres away.
    const int64_t y_lo = std::max<int64_t>(qy - r, 0), y_hi = std::min<int64_t>(qy + r, ny_ - 1);
    const int64_t x_lo = std::max<int64_t>(qx - r, 0), x_hi = std::min<int64_t>(qx + r, nx_ - 1);
    for (int64_t cy = y_lo; cy <= y_hi; ++cy) {
      const bool edge_row = cy == qy - r || cy == qy + r;
      if (edge_row) {
        for (int64_t cx = x_lo; cx <= x_hi; ++cx) visit(cx, cy);
      } else {
        if (qx - r >= 0 && qx - r < nx_) visit(qx - r, cy);
        if (r > 0 && qx + r >= 0 && qx + r < nx_) visit(qx + r, cy);
      }
    }
    const double bound_m = static_cast<double>(r) * cell_size_m_;
    if (best_item != std::numeric_limits<uint32_t>::max() && best_d2 < bound_m * bound_m) break;
  }
  if (best_item == std::numeric_limits<uint32_t>::max()) return std::nullopt;
  best.distance_m = std::sqrt(best_d2);
  return best;
}

}  // namespace mapserver::planning
