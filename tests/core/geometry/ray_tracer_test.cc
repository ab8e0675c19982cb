#include "server/core/geometry/ray_tracer.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdlib>
#include <limits>
#include <random>
#include <set>
#include <tuple>
#include <utility>
#include <vector>

namespace mapserver::geometry {
namespace {

using Cells = std::vector<TracedCell>;
using CellKey = std::tuple<int32_t, int32_t, int32_t>;

CellKey Key(const CellIndex& c) { return {c.x, c.y, c.z}; }

std::set<CellKey> CellSet(const Cells& cells) {
  std::set<CellKey> set;
  for (const TracedCell& c : cells) set.insert(Key(c.cell));
  return set;
}

double SumLengths(const Cells& cells) {
  double sum = 0.0;
  for (const TracedCell& c : cells) sum += c.length_m;
  return sum;
}

// Exact reference, independent of the incremental traversal: enumerate every border crossing of
// every axis in long double, sort them along the segment and walk them. Crossings closer than
// 1e-12 m are one crossing through an edge or corner.
Cells ReferenceTrace(const Eigen::Vector3d& start_m, const Eigen::Vector3d& end_m,
                     double cell_size_m) {
  const CellIndex first = CellOf(start_m, 1.0 / cell_size_m);
  const CellIndex last = CellOf(end_m, 1.0 / cell_size_m);
  const int32_t first_a[3] = {first.x, first.y, first.z};
  const int32_t last_a[3] = {last.x, last.y, last.z};
  const auto wide = [](double v) { return static_cast<long double>(v); };
  long double length_sq = 0.0L;
  for (int a = 0; a < 3; ++a) {
    const long double d = wide(end_m[a]) - wide(start_m[a]);
    length_sq += d * d;
  }
  const long double length = std::sqrt(length_sq);

  std::vector<std::pair<long double, int>> crossings;  // (distance from start [m], axis)
  for (int a = 0; a < 3; ++a) {
    const long double s0 = wide(start_m[a]);
    const long double delta = wide(end_m[a]) - s0;
    const int64_t step = last_a[a] > first_a[a] ? 1 : -1;
    // Border k separates cells k-1 and k; crossing it going up enters k, going down leaves it.
    for (int64_t k = first_a[a]; k != last_a[a]; k += step) {
      const int64_t border = step > 0 ? k + 1 : k;
      crossings.emplace_back(
          (static_cast<long double>(border) * wide(cell_size_m) - s0) / delta * length, a);
    }
  }
  std::sort(crossings.begin(), crossings.end());

  Cells cells;
  int32_t cell[3] = {first.x, first.y, first.z};
  long double t_entry = 0.0L;
  size_t i = 0;
  while (i < crossings.size()) {
    const long double t = std::max(crossings[i].first, t_entry);
    cells.push_back({CellIndex{cell[0], cell[1], cell[2]}, static_cast<double>(t - t_entry)});
    while (i < crossings.size() && crossings[i].first <= t + 1e-12L) {
      const int a = crossings[i].second;
      cell[a] += last_a[a] > first_a[a] ? 1 : -1;
      ++i;
    }
    t_entry = t;
  }
  cells.push_back({CellIndex{cell[0], cell[1], cell[2]},
                   static_cast<double>(std::max(length - t_entry, 0.0L))});
  return cells;
}

// Invariants every trace must satisfy, whatever the ray.
void ExpectValidTrace(const Cells& cells, const Eigen::Vector3d& start_m,
                      const Eigen::Vector3d& end_m, double cell_size_m) {
  ASSERT_FALSE(cells.empty());
  const double inv = 1.0 / cell_size_m;
  EXPECT_EQ(cells.front().cell, CellOf(start_m, inv));
  EXPECT_EQ(cells.back().cell, CellOf(end_m, inv));
  const double length = (end_m - start_m).norm();
  EXPECT_NEAR(SumLengths(cells), length, 1e-9 * std::max(length, 1.0));
  for (const TracedCell& c : cells) EXPECT_GE(c.length_m, 0.0);
  const Eigen::Vector3d line = end_m - start_m;
  for (size_t i = 1; i < cells.size(); ++i) {
    const CellIndex& a = cells[i - 1].cell;
    const CellIndex& b = cells[i].cell;
    const int d[3] = {b.x - a.x, b.y - a.y, b.z - a.z};
    EXPECT_FALSE(d[0] == 0 && d[1] == 0 && d[2] == 0) << "cell repeated at " << i;
    for (int k = 0; k < 3; ++k) {
      EXPECT_LE(std::abs(d[k]), 1) << "not a neighbour at " << i;
      // Monotone: an axis only steps in the direction of travel.
      if (d[k] != 0) {
        EXPECT_GT(d[k] * line[k], 0.0) << "stepped backwards at " << i;
      }
    }
  }
}

void ExpectCells(const Cells& actual, const std::vector<CellIndex>& cells,
                 const std::vector<double>& lengths_m) {
  ASSERT_EQ(actual.size(), cells.size());
  ASSERT_EQ(cells.size(), lengths_m.size());
  for (size_t i = 0; i < cells.size(); ++i) {
    EXPECT_EQ(actual[i].cell, cells[i]) << "cell " << i;
    EXPECT_NEAR(actual[i].length_m, lengths_m[i], 1e-12) << "cell " << i;
  }
}

TEST(CellOfTest, FloorsNegativeCoordinates) {
  EXPECT_EQ(CellOf(Eigen::Vector3d(-0.01, 0.0, 0.01), 10.0), (CellIndex{-1, 0, 0}));
  EXPECT_EQ(CellOf(Eigen::Vector3d(-0.1, -0.25, 0.25), 4.0), (CellIndex{-1, -1, 1}));
  EXPECT_EQ(CellOf(Eigen::Vector3d(-0.26, 0.5, 0.74), 4.0), (CellIndex{-2, 2, 2}));
  EXPECT_NE((CellIndex{1, 2, 3}), (CellIndex{1, 2, 4}));
}

TEST(RayTracerTest, AxisAlignedRaysBothSigns) {
  // Cell 0.25 m: every coordinate below is exact in binary.
  const double s = 0.25;
  for (int axis = 0; axis < 3; ++axis) {
    for (const double sign : {1.0, -1.0}) {
      SCOPED_TRACE(testing::Message() << "axis " << axis << " sign " << sign);
      Eigen::Vector3d start(0.125, 0.125, 0.125);
      Eigen::Vector3d end = start;
      start[axis] = sign * 0.125;
      end[axis] = sign * 0.875;  // 0.75 m along the axis: cells 0..3 (or -1..-4)
      std::vector<CellIndex> expected;
      for (int i = 0; i < 4; ++i) {
        int32_t c[3] = {0, 0, 0};
        c[axis] = sign > 0 ? i : -1 - i;
        expected.push_back({c[0], c[1], c[2]});
      }
      const Cells cells = TraceRayCells(start, end, s);
      ExpectCells(cells, expected, {0.125, 0.25, 0.25, 0.125});
      ExpectValidTrace(cells, start, end, s);
      // The reverse ray visits the same cells in reverse order.
      Cells reverse = TraceRayCells(end, start, s);
      std::reverse(expected.begin(), expected.end());
      ExpectCells(reverse, expected, {0.125, 0.25, 0.25, 0.125});
    }
  }
}

TEST(RayTracerTest, AxisAlignedRayAtDecimalCellSize) {
  const Eigen::Vector3d start(0.05, -0.05, 0.05);
  const Eigen::Vector3d end(0.35, -0.05, 0.05);
  const Cells cells = TraceRayCells(start, end, 0.1);
  ASSERT_EQ(cells.size(), 4u);
  for (int i = 0; i < 4; ++i) {
    EXPECT_EQ(cells[static_cast<size_t>(i)].cell, (CellIndex{i, -1, 0}));
  }
  EXPECT_NEAR(cells[0].length_m, 0.05, 1e-12);
  EXPECT_NEAR(cells[1].length_m, 0.1, 1e-12);
  EXPECT_NEAR(cells[2].length_m, 0.1, 1e-12);
  EXPECT_NEAR(cells[3].length_m, 0.05, 1e-12);
}

TEST(RayTracerTest, StartAndEndInOneCell) {
  const Eigen::Vector3d start(0.01, 0.02, 0.03);
  const Eigen::Vector3d end(0.09, 0.08, 0.07);
  const Cells cells = TraceRayCells(start, end, 0.1);
  ASSERT_EQ(cells.size(), 1u);
  EXPECT_EQ(cells[0].cell, (CellIndex{0, 0, 0}));
  EXPECT_DOUBLE_EQ(cells[0].length_m, (end - start).norm());

  const Eigen::Vector3d neg_start(-0.39, -0.31, -0.38);
  const Eigen::Vector3d neg_end(-0.32, -0.38, -0.33);
  const Cells neg = TraceRayCells(neg_start, neg_end, 0.1);
  ASSERT_EQ(neg.size(), 1u);
  EXPECT_EQ(neg[0].cell, (CellIndex{-4, -4, -4}));
  EXPECT_DOUBLE_EQ(neg[0].length_m, (neg_end - neg_start).norm());
}

TEST(RayTracerTest, ZeroLengthRayVisitsStartCellOnce) {
  const Eigen::Vector3d p(-1.234, 5.678, -0.01);
  const Cells cells = TraceRayCells(p, p, 0.2);
  ASSERT_EQ(cells.size(), 1u);
  EXPECT_EQ(cells[0].cell, CellOf(p, 5.0));
  EXPECT_EQ(cells[0].length_m, 0.0);
  // Also exactly on a corner.
  const Eigen::Vector3d corner(0.5, -0.5, 0.25);
  const Cells at_corner = TraceRayCells(corner, corner, 0.25);
  ASSERT_EQ(at_corner.size(), 1u);
  EXPECT_EQ(at_corner[0].cell, (CellIndex{2, -2, 1}));
  EXPECT_EQ(at_corner[0].length_m, 0.0);
}

TEST(RayTracerTest, DiagonalThroughCornersStepsAllAxesAtOnce) {
  const Eigen::Vector3d start(0.05, 0.05, 0.05);
  const Eigen::Vector3d end(0.95, 0.95, 0.95);
  const Cells cells = TraceRayCells(start, end, 0.1);
  ASSERT_EQ(cells.size(), 10u);
  const double sqrt3 = std::sqrt(3.0);
  for (int i = 0; i < 10; ++i) {
    const TracedCell& c = cells[static_cast<size_t>(i)];
    EXPECT_EQ(c.cell, (CellIndex{i, i, i}));
    const double expected = (i == 0 || i == 9) ? 0.05 * sqrt3 : 0.1 * sqrt3;
    EXPECT_NEAR(c.length_m, expected, 1e-9);
  }
  ExpectValidTrace(cells, start, end, 0.1);

  // Backwards, with offsets that do not round alike on the three axes, and negative cells.
  const Eigen::Vector3d b_start(0.15, -0.25, 0.55);
  const Eigen::Vector3d b_end(-0.75, -1.15, -0.35);
  const Cells back = TraceRayCells(b_start, b_end, 0.1);
  ASSERT_EQ(back.size(), 10u);
  for (int i = 0; i < 10; ++i) {
    EXPECT_EQ(back[static_cast<size_t>(i)].cell, (CellIndex{1 - i, -3 - i, 5 - i})) << i;
  }
  ExpectValidTrace(back, b_start, b_end, 0.1);
}

TEST(RayTracerTest, DiagonalThroughEdgesStepsTwoAxesAtOnce) {
  // In the z = 0.125 plane along the xy diagonal through cell edges, cell 0.25 m.
  const Eigen::Vector3d start(0.125, 0.125, 0.125);
  const Eigen::Vector3d end(1.125, -0.875, 0.125);
  const Cells cells = TraceRayCells(start, end, 0.25);
  const double sqrt2 = std::sqrt(2.0);
  ExpectCells(cells, {{0, 0, 0}, {1, -1, 0}, {2, -2, 0}, {3, -3, 0}, {4, -4, 0}},
              {0.125 * sqrt2, 0.25 * sqrt2, 0.25 * sqrt2, 0.25 * sqrt2, 0.125 * sqrt2});
}

TEST(RayTracerTest, RayThroughOneCornerOnly) {
  // Passes exactly through the corner (0.5, 0.5) between four cells, at half its length.
  const Eigen::Vector3d start(0.375, 0.3, 0.125);
  const Eigen::Vector3d end(0.625, 0.7, 0.125);
  const Cells cells = TraceRayCells(start, end, 0.25);
  // (1,1) -> corner -> (2,2): cells (1,2) and (2,1) are touched only at the corner.
  const double half = 0.5 * (end - start).norm();
  ExpectCells(cells, {{1, 1, 0}, {2, 2, 0}}, {half, half});
}

TEST(RayTracerTest, StartOnBorder) {
  const double s = 0.25;
  // Positive direction: the border at x = 0.5 starts cell 2, which the ray then traverses.
  const Eigen::Vector3d start(0.5, 0.125, 0.125);
  ExpectCells(TraceRayCells(start, Eigen::Vector3d(1.125, 0.125, 0.125), s),
              {{2, 0, 0}, {3, 0, 0}, {4, 0, 0}}, {0.25, 0.25, 0.125});
  // Negative direction: start's cell 2 is left at once (visited first, with length 0).
  ExpectCells(TraceRayCells(start, Eigen::Vector3d(0.125, 0.125, 0.125), s),
              {{2, 0, 0}, {1, 0, 0}, {0, 0, 0}}, {0.0, 0.25, 0.125});
  // Negative coordinates: x = -0.5 is the lower border of cell -2.
  const Eigen::Vector3d neg(-0.5, 0.125, 0.125);
  ExpectCells(TraceRayCells(neg, Eigen::Vector3d(-0.875, 0.125, 0.125), s),
              {{-2, 0, 0}, {-3, 0, 0}, {-4, 0, 0}}, {0.0, 0.25, 0.125});
  ExpectCells(TraceRayCells(neg, Eigen::Vector3d(-0.125, 0.125, 0.125), s),
              {{-2, 0, 0}, {-1, 0, 0}}, {0.25, 0.125});
  // Starting on a corner, diagonally away from it.
  ExpectCells(TraceRayCells(Eigen::Vector3d(0.5, 0.5, 0.5), Eigen::Vector3d(0.0, 0.0, 0.0), s),
              {{2, 2, 2}, {1, 1, 1}, {0, 0, 0}},
              {0.0, 0.25 * std::sqrt(3.0), 0.25 * std::sqrt(3.0)});
}

TEST(RayTracerTest, EndOnBorder) {
  const double s = 0.25;
  // Positive direction: end x = 0.5 belongs to cell 2, reached with length 0.
  ExpectCells(
      TraceRayCells(Eigen::Vector3d(0.125, 0.125, 0.125), Eigen::Vector3d(0.5, 0.125, 0.125), s),
      {{0, 0, 0}, {1, 0, 0}, {2, 0, 0}}, {0.125, 0.25, 0.0});
  // Negative direction: end x = 0.5 is inside the last traversed cell 2.
  ExpectCells(
      TraceRayCells(Eigen::Vector3d(1.125, 0.125, 0.125), Eigen::Vector3d(0.5, 0.125, 0.125), s),
      {{4, 0, 0}, {3, 0, 0}, {2, 0, 0}}, {0.125, 0.25, 0.25});
  // Border to border.
  ExpectCells(
      TraceRayCells(Eigen::Vector3d(0.25, 0.125, 0.125), Eigen::Vector3d(0.75, 0.125, 0.125), s),
      {{1, 0, 0}, {2, 0, 0}, {3, 0, 0}}, {0.25, 0.25, 0.0});
}

TEST(RayTracerTest, RayAlongBorderPlaneNeverCrossesIt) {
  // y and z sit exactly on borders and do not change: only x steps.
  const Cells cells =
      TraceRayCells(Eigen::Vector3d(0.125, 0.5, -0.25), Eigen::Vector3d(0.625, 0.5, -0.25), 0.25);
  ExpectCells(cells, {{0, 2, -1}, {1, 2, -1}, {2, 2, -1}}, {0.125, 0.25, 0.125});
  // A tiny component that stays within one slab does not step either.
  const Cells tiny = TraceRayCells(Eigen::Vector3d(0.125, 0.3, 0.1),
                                   Eigen::Vector3d(0.625, 0.3 + 1e-12, 0.1), 0.25);
  ASSERT_EQ(tiny.size(), 3u);
  for (const TracedCell& c : tiny) EXPECT_EQ(c.cell.y, 1);
}

TEST(RayTracerTest, NegativeCoordinates) {
  const Eigen::Vector3d start(-0.05, -0.01, 0.05);
  const Eigen::Vector3d end(0.05, -0.01, 0.05);
  const Cells cells = TraceRayCells(start, end, 0.1);
  ASSERT_EQ(cells.size(), 2u);
  EXPECT_EQ(cells[0].cell, (CellIndex{-1, -1, 0}));
  EXPECT_EQ(cells[1].cell, (CellIndex{0, -1, 0}));
  EXPECT_NEAR(cells[0].length_m, 0.05, 1e-12);
  EXPECT_NEAR(cells[1].length_m, 0.05, 1e-12);

  const Eigen::Vector3d s2(-1.03, -2.07, -0.51);
  const Eigen::Vector3d e2(-0.21, 0.33, -3.9);
  const Cells c2 = TraceRayCells(s2, e2, 0.2);
  ExpectValidTrace(c2, s2, e2, 0.2);
  EXPECT_EQ(c2.front().cell, (CellIndex{-6, -11, -3}));
  EXPECT_EQ(c2.back().cell, (CellIndex{-2, 1, -20}));
}

TEST(RayTracerTest, LongRay80mAt10cm) {
  const Eigen::Vector3d start(0.03, -0.07, 1.2);
  const Eigen::Vector3d dir = Eigen::Vector3d(0.8, -0.5, 0.1).normalized();
  const Eigen::Vector3d end = start + 80.0 * dir;
  const Cells cells = TraceRayCells(start, end, 0.1);
  ExpectValidTrace(cells, start, end, 0.1);
  const CellIndex a = CellOf(start, 10.0);
  const CellIndex b = CellOf(end, 10.0);
  const int steps = std::abs(b.x - a.x) + std::abs(b.y - a.y) + std::abs(b.z - a.z);
  EXPECT_EQ(cells.size(), static_cast<size_t>(steps) + 1);  // no corner hits on this ray
  EXPECT_GT(cells.size(), 800u);
  EXPECT_LT(cells.size(), 3u * 800u + 3u);
  EXPECT_NEAR(SumLengths(cells), 80.0, 80.0 * 1e-9);

  // Along an axis: exactly 801 cells.
  const Cells axis =
      TraceRayCells(Eigen::Vector3d(0.05, 0.05, 0.05), Eigen::Vector3d(80.05, 0.05, 0.05), 0.1);
  ASSERT_EQ(axis.size(), 801u);
  EXPECT_NEAR(SumLengths(axis), 80.0, 80.0 * 1e-9);
  for (size_t i = 1; i + 1 < axis.size(); ++i) EXPECT_NEAR(axis[i].length_m, 0.1, 1e-9);
}

TEST(RayTracerTest, InvalidInputVisitsNothing) {
  const double nan = std::numeric_limits<double>::quiet_NaN();
  const double inf = std::numeric_limits<double>::infinity();
  const Eigen::Vector3d p(0.1, 0.2, 0.3);
  EXPECT_TRUE(TraceRayCells(Eigen::Vector3d(nan, 0, 0), p, 0.1).empty());
  EXPECT_TRUE(TraceRayCells(p, Eigen::Vector3d(0, inf, 0), 0.1).empty());
  EXPECT_TRUE(TraceRayCells(p, Eigen::Vector3d(0, 0, 1e12), 0.1).empty());
  EXPECT_TRUE(TraceRayCells(p, p, 0.0).empty());
  EXPECT_TRUE(TraceRayCells(p, p, -0.1).empty());
  EXPECT_TRUE(TraceRayCells(p, p, nan).empty());
}

TEST(RayTracerTest, VisitorByReferenceKeepsState) {
  struct Accumulator {
    double sum_m = 0.0;
    int count = 0;
    void operator()(const CellIndex& /*cell*/, double length_m) {
      sum_m += length_m;
      ++count;
    }
  };
  Accumulator acc;
  const Eigen::Vector3d start(-3.3, 1.7, 0.4);
  const Eigen::Vector3d end(5.1, -2.2, 7.9);
  TraceRay(start, end, 0.37, acc);
  EXPECT_EQ(static_cast<size_t>(acc.count), TraceRayCells(start, end, 0.37).size());
  EXPECT_NEAR(acc.sum_m, (end - start).norm(), 1e-12);
}

// Several thousand random rays against the exact reference, plus a sampling cross-check of the
// reference itself on a subset.
TEST(RayTracerTest, RandomRaysMatchExactReference) {
  std::mt19937_64 rng(20240611);
  std::uniform_real_distribution<double> coord(-20.0, 20.0);
  std::uniform_real_distribution<double> unit(-1.0, 1.0);
  std::uniform_real_distribution<double> fraction(0.0, 1.0);
  int rays = 0;
  int sampled_rays = 0;
  for (const double s : {0.1, 0.2, 0.37}) {
    for (int r = 0; r < 1500; ++r) {
      const Eigen::Vector3d start(coord(rng), coord(rng), coord(rng));
      Eigen::Vector3d end;
      if (r % 3 == 0) {
        // Short rays: same cell, neighbours, a few cells.
        end = start + Eigen::Vector3d(unit(rng), unit(rng), unit(rng)) * (3.0 * s * fraction(rng));
      } else {
        end = Eigen::Vector3d(coord(rng), coord(rng), coord(rng));
      }
      SCOPED_TRACE(testing::Message() << "cell " << s << " ray " << r);
      const Cells cells = TraceRayCells(start, end, s);
      ExpectValidTrace(cells, start, end, s);
      const Cells reference = ReferenceTrace(start, end, s);
      EXPECT_EQ(CellSet(cells), CellSet(reference));
      ASSERT_EQ(cells.size(), reference.size());
      for (size_t i = 0; i < cells.size(); ++i) {
        ASSERT_EQ(cells[i].cell, reference[i].cell) << "cell " << i;
        ASSERT_NEAR(cells[i].length_m, reference[i].length_m, 1e-6) << "cell " << i;
      }
      ++rays;

      if (r % 25 == 0) {
        // Fine sampling: every sampled cell is visited; every visited cell clearly longer than
        // the sample spacing is sampled.
        constexpr int kSamples = 20000;
        const double length = (end - start).norm();
        const double spacing = length / kSamples;
        std::set<CellKey> sampled;
        for (int i = 0; i < kSamples; ++i) {
          const double f = (i + 0.5) / kSamples;
          sampled.insert(Key(CellOf(start + f * (end - start), 1.0 / s)));
        }
        const std::set<CellKey> visited = CellSet(cells);
        for (const CellKey& k : sampled) EXPECT_EQ(visited.count(k), 1u);
        for (const TracedCell& c : cells) {
          if (c.length_m > 2.0 * spacing) {
            EXPECT_EQ(sampled.count(Key(c.cell)), 1u);
          }
        }
        ++sampled_rays;
      }
    }
  }
  EXPECT_EQ(rays, 4500);
  EXPECT_EQ(sampled_rays, 180);
}

// Rays from and to grid corners and borders at decimal cell sizes: crossings tie on purpose and
// rounding decides which side of a border a point falls. Every trace must stay valid (no
// negative length, ends in CellOf(end)) and agree with the exact reference.
TEST(RayTracerTest, RaysBetweenBordersAndCornersMatchReference) {
  std::mt19937_64 rng(77);
  std::uniform_int_distribution<int> index(-60, 60);
  std::uniform_int_distribution<int> small(-4, 4);
  std::uniform_real_distribution<double> coord(-6.0, 6.0);
  for (const double s : {0.1, 0.2, 0.37}) {
    for (int r = 0; r < 1000; ++r) {
      Eigen::Vector3d start(index(rng) * s, index(rng) * s, index(rng) * s);
      Eigen::Vector3d end;
      if (r % 2 == 0) {
        // Small integer offsets: lattice directions that pass through edges and corners.
        end = start + Eigen::Vector3d(small(rng) * s, small(rng) * s, small(rng) * s);
      } else {
        end = Eigen::Vector3d(index(rng) * s, coord(rng), index(rng) * s);
      }
      if (r % 3 == 1) std::swap(start, end);
      SCOPED_TRACE(testing::Message() << "cell " << s << " ray " << r);
      const Cells cells = TraceRayCells(start, end, s);
      ExpectValidTrace(cells, start, end, s);
      const Cells reference = ReferenceTrace(start, end, s);
      ASSERT_EQ(cells.size(), reference.size());
      for (size_t i = 0; i < cells.size(); ++i) {
        ASSERT_EQ(cells[i].cell, reference[i].cell) << "cell " << i;
        ASSERT_NEAR(cells[i].length_m, reference[i].length_m, 1e-6) << "cell " << i;
      }
    }
  }
}

}  // namespace
}  // namespace mapserver::geometry
