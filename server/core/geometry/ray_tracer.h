// Ray tracing through a uniform 3D grid: which cells a segment passes and how far it runs in
// each (thesis ch. 7.3.3.1, Algorithm 1). This is the hot path of map integration.
//
// Header-only so that the visitor inlines into the traversal loop. Pure functions on Eigen and
// std types; thread-safe (no shared state).
//
// Grid convention: with cell size s, cell (i, j, k) covers [i*s, (i+1)*s) x [j*s, (j+1)*s) x
// [k*s, (k+1)*s) in the frame of the points (metres); the index of a coordinate is
// floor(coordinate / s), so -0.01 lies in cell -1 for any s > 0.01.
#pragma once

#include <Eigen/Core>
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <limits>
#include <vector>

namespace mapserver::geometry {

struct CellIndex {
  int32_t x = 0;
  int32_t y = 0;
  int32_t z = 0;

  friend bool operator==(const CellIndex& a, const CellIndex& b) {
    return a.x == b.x && a.y == b.y && a.z == b.z;
  }
  friend bool operator!=(const CellIndex& a, const CellIndex& b) { return !(a == b); }
};

// The cell containing `p_m`, given 1 / cell size [1/m]. Precondition: every |p_m[a] *
// inv_cell_size| < 2^31 - 1 and finite (TraceRay checks this; callers of CellOf must).
inline CellIndex CellOf(const Eigen::Vector3d& p_m, double inv_cell_size) {
  return CellIndex{static_cast<int32_t>(std::floor(p_m.x() * inv_cell_size)),
                   static_cast<int32_t>(std::floor(p_m.y() * inv_cell_size)),
                   static_cast<int32_t>(std::floor(p_m.z() * inv_cell_size))};
}

namespace internal {

// Traversal state of one axis: the next border crossing and how to step across it.
struct RayAxis {
  double t_next_m = 0.0;   // parameter [m along the segment] of the next crossing; +inf: none left
  double t_delta_m = 0.0;  // parameter between two borders of this axis (cell size / |direction|)
  int32_t cell = 0;        // current cell index on this axis
  int32_t step = 1;        // +1 or -1
  int32_t end_cell = 0;    // the index of CellOf(end) on this axis
};

inline void CrossBorder(RayAxis& axis) {
  axis.cell += axis.step;
  axis.t_next_m = axis.cell == axis.end_cell ? std::numeric_limits<double>::infinity()
                                             : axis.t_next_m + axis.t_delta_m;
}

}  // namespace internal

// Visits, in order from `start_m` to `end_m`, every cell the segment passes through, calling
// `visit(const CellIndex& cell, double length_m)` with the length [m] of the segment inside it.
//
// - The first visited cell is CellOf(start), the last CellOf(end); the lengths sum to
//   |end - start| up to rounding and are never negative.
// - Consecutive cells are face, edge or corner neighbours: where the segment passes exactly
//   through a cell edge or corner (crossing parameters equal within 1e-9 cell sizes), all those
//   axes step at once, and cells touched only at that edge or corner are not visited.
// - Zero-length segment, or start and end in one cell: one visit with the distance.
// - Only the first and the last cell can get length 0: the first when start lies on the border
//   the segment leaves through (e.g. x = 0.5 m, s = 0.25 m, heading -x: cell 2 gets 0, then
//   cell 1), the last when end lies on the border the segment enters through. Callers that
//   count traversals may skip zero-length visits.
// - An axis on which start and end share a cell index is never stepped, so zero direction
//   components never cross, and each axis steps exactly |CellOf(end) - CellOf(start)| times:
//   at most that sum + 1 visits, whatever the rounding.
// - Invalid input (cell_size_m not > 0, a non-finite coordinate, or a coordinate whose cell
//   index does not fit int32) visits nothing.
//
// Cost per visited cell: two comparisons to find the next crossing, the visitor call, an add;
// no division, allocation or indirect call inside the loop. The branchy form is deliberate: a
// branch-free update puts compare and select on the loop-carried path and measured slower.
template <typename Visitor>
inline void TraceRay(const Eigen::Vector3d& start_m, const Eigen::Vector3d& end_m,
                     double cell_size_m, Visitor&& visit) {
  constexpr double kInf = std::numeric_limits<double>::infinity();
  // Largest cell index magnitude such that index +- 1 still fits int32.
  constexpr double kMaxCellUnits = 2147483646.0;
  if (!(cell_size_m > 0.0) || !std::isfinite(cell_size_m)) return;
  const double inv_cell_size = 1.0 / cell_size_m;

  // Coordinates in cell units: borders are the integers and the cell index is the floor, exactly
  // as in CellOf, so the traversal and CellOf agree on which side of a border a point lies.
  const Eigen::Vector3d start_u = start_m * inv_cell_size;
  const Eigen::Vector3d end_u = end_m * inv_cell_size;
  for (int a = 0; a < 3; ++a) {
    // Written so that NaN fails too.
    if (!(std::abs(start_u[a]) < kMaxCellUnits) || !(std::abs(end_u[a]) < kMaxCellUnits)) return;
  }

  const Eigen::Vector3d line_m = end_m - start_m;
  const double length_m = line_m.norm();
  internal::RayAxis axes[3];
  for (int a = 0; a < 3; ++a) {
    internal::RayAxis& axis = axes[a];
    axis.cell = static_cast<int32_t>(std::floor(start_u[a]));
    axis.end_cell = static_cast<int32_t>(std::floor(end_u[a]));
    axis.step = axis.end_cell < axis.cell ? -1 : 1;
    if (axis.end_cell == axis.cell) {
      axis.t_next_m = kInf;
      axis.t_delta_m = 0.0;
      continue;
    }
    // Different cells imply line_m[a] != 0 and length_m > 0. Algorithm 1's gamma along the
    // normalised direction d = line / length: t_delta = s / |d[a]|, without dividing by length.
    axis.t_delta_m = cell_size_m * length_m / std::abs(line_m[a]);
    // Fraction of the start cell still ahead in the direction of travel, in [0, 1].
    const double cell_u = static_cast<double>(axis.cell);
    const double ahead = axis.step > 0 ? cell_u + 1.0 - start_u[a] : start_u[a] - cell_u;
    axis.t_next_m = ahead * axis.t_delta_m;
    // A denormal line component can overflow these; unfinished axes must stay finite so that
    // the loop below always crosses a border.
    constexpr double kHuge = 1e300;
    axis.t_delta_m = std::min(axis.t_delta_m, kHuge);
    axis.t_next_m = std::min(axis.t_next_m, kHuge);
  }
  internal::RayAxis x = axes[0];
  internal::RayAxis y = axes[1];
  internal::RayAxis z = axes[2];

  // Crossings within this tolerance of the first one are one crossing through an edge or corner.
  const double tie_tolerance_m = 1e-9 * cell_size_m;
  double t_entry_m = 0.0;  // parameter where the segment entered the current cell
  // Leaves the current cell through `first`'s border (the nearest) and any border tied with it.
  const auto leave = [&](internal::RayAxis& first, internal::RayAxis& other_a,
                         internal::RayAxis& other_b) {
    const double t_cross_m = first.t_next_m;
    // Clipped at the segment's end: rounding must not let the lengths overshoot (Algorithm 1
    // as printed gives the last cell a full gamma step).
    const double t_exit_m = std::min(t_cross_m, length_m);
    visit(CellIndex{x.cell, y.cell, z.cell}, t_exit_m - t_entry_m);
    t_entry_m = t_exit_m;
    const double t_tie_m = t_cross_m + tie_tolerance_m;
    internal::CrossBorder(first);
    if (other_a.t_next_m <= t_tie_m) [[unlikely]] {
      internal::CrossBorder(other_a);
    }
    if (other_b.t_next_m <= t_tie_m) [[unlikely]] {
      internal::CrossBorder(other_b);
    }
  };
  // Every pass crosses at least one border of an unfinished axis (finished ones sit at +inf), so
  // it runs at most |dx| + |dy| + |dz| times.
  for (;;) {
    if (x.t_next_m <= y.t_next_m) {
      if (x.t_next_m <= z.t_next_m) {
        if (x.t_next_m == kInf) break;  // x is the minimum, so every axis is done
        leave(x, y, z);
        continue;
      }
    } else if (y.t_next_m <= z.t_next_m) {
      leave(y, x, z);
      continue;
    }
    leave(z, x, y);
  }
  visit(CellIndex{x.cell, y.cell, z.cell}, length_m - t_entry_m);
}

struct TracedCell {
  CellIndex cell;
  double length_m = 0.0;
};

// TraceRay collected into a vector (for tests and tools; the map integrates via TraceRay).
inline std::vector<TracedCell> TraceRayCells(const Eigen::Vector3d& start_m,
                                             const Eigen::Vector3d& end_m, double cell_size_m) {
  std::vector<TracedCell> cells;
  TraceRay(start_m, end_m, cell_size_m, [&cells](const CellIndex& cell, double length_m) {
    cells.push_back(TracedCell{cell, length_m});
  });
  return cells;
}

}  // namespace mapserver::geometry
