#include "server/core/mapping/scan_scratch.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <limits>
#include <thread>

namespace mapserver::mapping {
namespace {

struct PreparedRay {
  Eigen::Vector3d end_m;
  uint32_t point;
  bool hit;
};

// Transforms the points into the map frame and clips rays at max range.
void PrepareRays(const MapConfig& config, const ScanInput& input, std::vector<PreparedRay>& rays,
                 TraceCounts& counts) {
  const Eigen::Vector3d origin = input.T_map_sensor.translation();
  const Eigen::Matrix3d R = input.T_map_sensor.linear();
  rays.clear();
  rays.reserve(input.points_sensor.size());
  for (size_t i = 0; i < input.points_sensor.size(); ++i) {
    const PointXYZI& p = input.points_sensor[i];
    if (!std::isfinite(p.x) || !std::isfinite(p.y) || !std::isfinite(p.z)) {
      ++counts.skipped;
      continue;
    }
    const Eigen::Vector3d d(p.x, p.y, p.z);
    const double range = d.norm();
    if (range < config.min_range_m) {
      ++counts.skipped;
      continue;
    }
    ++counts.rays;
    if (range > config.max_range_m) {
      ++counts.clipped;
      rays.push_back({origin + R * d * (config.max_range_m / range), static_cast<uint32_t>(i), false});
    } else {
      ++counts.hits;
      rays.push_back({origin + R * d, static_cast<uint32_t>(i), true});
    }
  }
}

void BoundsOf(const Eigen::Vector3d& origin, std::span<const PreparedRay> rays, double inv_cell,
              BlockCoord& lo, BlockCoord& hi) {
  Eigen::Vector3d mn = origin, mx = origin;
  for (const PreparedRay& r : rays) {
    mn = mn.cwiseMin(r.end_m);
    mx = mx.cwiseMax(r.end_m);
  }
  lo = BlockOfCell(geometry::CellOf(mn, inv_cell));
  hi = BlockOfCell(geometry::CellOf(mx, inv_cell));
}

}  // namespace

void ScanScratch::Reset(const BlockCoord& lo, const BlockCoord& hi) {
  used_ = 0;
  counts_ = {};
  grid_lo_ = lo;
  const size_t nx = static_cast<size_t>(hi.x - lo.x + 1), ny = static_cast<size_t>(hi.y - lo.y + 1),
               nz = static_cast<size_t>(hi.z - lo.z + 1);
  grid_stride_ = {1, nx, nx * ny};
  grid_.assign(nx * ny * nz, 0u);
}

ScanScratch::Block3* ScanScratch::NewBlockAtGrid(size_t gi, const BlockCoord& b) {
  uint32_t& slot = grid_[gi];
  if (used_ == blocks_.size()) blocks_.push_back(std::make_unique<Block3>());
  Block3* blk = blocks_[used_].get();
  blk->coord = b;
  blk->cells.fill(MissAccumulator{});
  blk->hit_slot.fill(ScanBlockUpdate::kNoHit);
  blk->hits.clear();
  ++used_;
  slot = static_cast<uint32_t>(used_);
  return blk;
}

ScanBlockUpdate ScanScratch::UpdateOfBlock(size_t i) const {
  const Block3& b = *blocks_[i];
  ScanBlockUpdate u;
  u.cells = b.cells.data();
  u.hit_slot = b.hit_slot.data();
  u.hits = b.hits;
  for (size_t l = 0; l < static_cast<size_t>(kBlockCells); ++l) {
    if (b.cells[l].misses > 0.f || b.hit_slot[l] != ScanBlockUpdate::kNoHit) {
      u.touched[l >> 6] |= uint64_t{1} << (l & 63);
    }
  }
  return u;
}

size_t ScanScratch::MemoryBytes() const {
  size_t bytes = sizeof(*this) + grid_.capacity() * sizeof(uint32_t);
  for (const auto& b : blocks_) bytes += sizeof(Block3) + b->hits.capacity() * sizeof(ScanAccumulator);
  return bytes;
}

// Traces rays into one scratch. The traversal is Algorithm 1 (incremental per-axis border
// parameters, all tied axes stepping at once through edges and corners) with the block and the
// in-block index carried along incrementally, so a step costs a few compares and two adds; it
// visits exactly the cells of geometry::TraceRay (tested in scan_scratch_test.cc).
class ScanTracer {
 public:
  ScanTracer(const MapConfig& config, const ScanInput& input, ScanScratch& scratch)
      : input_(input),
        scratch_(scratch),
        cell_m_(config.voxel_size_m),
        inv_cell_(1.0 / config.voxel_size_m),
        origin_m_(input.T_map_sensor.translation()),
        product_(config.measurement.merge == MergeMethod::kNormalizedProduct) {
    origin_u_ = origin_m_ * inv_cell_;
  }

  void Trace(std::span<const PreparedRay> rays) {
    for (const PreparedRay& r : rays) TraceOne(r);
  }

 private:
  void TraceOne(const PreparedRay& ray) {
    constexpr double kInf = std::numeric_limits<double>::infinity();
    const Eigen::Vector3d line_m = ray.end_m - origin_m_;
    const double length_m = line_m.norm();
    const Eigen::Vector3d end_u = ray.end_m * inv_cell_;
    int32_t cell[3], remaining[3], step[3];
    double t_max[3], t_delta[3];
    int32_t total = 0;
    for (int a = 0; a < 3; ++a) {
      cell[a] = static_cast<int32_t>(std::floor(origin_u_[a]));
      const auto end_cell = static_cast<int32_t>(std::floor(end_u[a]));
      const int32_t diff = end_cell - cell[a];
      remaining[a] = diff < 0 ? -diff : diff;
      total += remaining[a];
      step[a] = diff < 0 ? -1 : 1;
      if (diff == 0) {
        t_max[a] = kInf;
        t_delta[a] = 0.0;
        continue;
      }
      t_delta[a] = cell_m_ * length_m / std::abs(line_m[a]);
      const double cu = static_cast<double>(cell[a]);
      const double frac = diff > 0 ? (cu + 1.0 - origin_u_[a]) : (origin_u_[a] - cu);
      t_max[a] = frac * t_delta[a];
    }
    // Per-axis state in scalars so that it stays in registers; updates are branch-free selects,
    // the only branch is the (rarer) step into a neighbouring block.
    int32_t bx = cell[0] >> kBlockShift, by = cell[1] >> kBlockShift, bz = cell[2] >> kBlockShift;
    int32_t lx = cell[0] & kBlockMask, ly = cell[1] & kBlockMask, lz = cell[2] & kBlockMask;
    int32_t rx = remaining[0], ry = remaining[1], rz = remaining[2];
    double tx = t_max[0], ty = t_max[1], tz = t_max[2];
    const double dx = t_delta[0], dy = t_delta[1], dz = t_delta[2];
    const int32_t sx = step[0], sy = step[1], sz = step[2];
    const auto stride_y = static_cast<ptrdiff_t>(scratch_.grid_stride_[1]);
    const auto stride_z = static_cast<ptrdiff_t>(scratch_.grid_stride_[2]);
    auto gi = static_cast<ptrdiff_t>(scratch_.GridIndex({bx, by, bz}));
    ScanScratch::Block3* blk = scratch_.BlockAtGrid(static_cast<size_t>(gi), {bx, by, bz});
    MissAccumulator* cells = blk->cells.data();
    const double tie_m = 1e-9 * cell_m_;
    double t_entry = 0.0;
    scratch_.counts_.steps += static_cast<size_t>(total) + 1;
    // One axis steps per iteration. Where the segment passes exactly through an edge or a
    // corner, the axes step one after the other and the cells in between get a visit of length
    // zero; such visits are not counted, which gives the cells of geometry::TraceRay.
    const auto visit = [&](double t_exit) {
      const double len = t_exit - t_entry;
      if (len > tie_m) {
        MissAccumulator& m = cells[lx | (ly << kBlockShift) | (lz << (2 * kBlockShift))];
        m.misses += 1.f;
        m.length_m += static_cast<float>(len);
      }
      t_entry = t_exit;
    };
    const auto next_block = [&] {
      blk = scratch_.BlockAtGrid(static_cast<size_t>(gi), {bx, by, bz});
      cells = blk->cells.data();
    };
    // The start cell always counts, even when the origin lies on the border it leaves through
    // (length 0); the loop's first visit of it then has length 0 and is skipped.
    if (total > 0) {
      const double t_exit = std::min(std::min(std::min(tx, ty), tz), length_m);
      MissAccumulator& m0 = cells[lx | (ly << kBlockShift) | (lz << (2 * kBlockShift))];
      m0.misses += 1.f;
      m0.length_m += static_cast<float>(t_exit);
      t_entry = t_exit;
    }
    while (total > 0) {
      --total;
      if (tx < ty && tx < tz) {
        visit(std::min(tx, length_m));
        tx = --rx == 0 ? kInf : tx + dx;
        lx += sx;
        if (static_cast<uint32_t>(lx) > static_cast<uint32_t>(kBlockMask)) {
          lx &= kBlockMask;
          bx += sx;
          gi += sx;
          next_block();
        }
      } else if (ty < tz) {
        visit(std::min(ty, length_m));
        ty = --ry == 0 ? kInf : ty + dy;
        ly += sy;
        if (static_cast<uint32_t>(ly) > static_cast<uint32_t>(kBlockMask)) {
          ly &= kBlockMask;
          by += sy;
          gi += sy * stride_y;
          next_block();
        }
      } else {
        visit(std::min(tz, length_m));
        tz = --rz == 0 ? kInf : tz + dz;
        lz += sz;
        if (static_cast<uint32_t>(lz) > static_cast<uint32_t>(kBlockMask)) {
          lz &= kBlockMask;
          bz += sz;
          gi += sz * stride_z;
          next_block();
        }
      }
    }
    const size_t l = static_cast<size_t>(lx | (ly << kBlockShift) | (lz << (2 * kBlockShift)));
    if (!ray.hit) {
      cells[l].misses += 1.f;
      cells[l].length_m += static_cast<float>(length_m - t_entry);
      return;
    }
    uint16_t& slot = blk->hit_slot[l];
    if (slot == ScanBlockUpdate::kNoHit) {
      slot = static_cast<uint16_t>(blk->hits.size());
      blk->hits.emplace_back();
    }
    ScanAccumulator& acc = blk->hits[slot];
    const DynamicProbabilities p =
        input_.probabilities.empty() ? DynamicProbabilities{} : input_.probabilities[ray.point];
    acc.hits += 1;
    acc.sum_p[0] += p.p_static;
    acc.sum_p[1] += p.p_movable;
    acc.sum_p[2] += p.p_moving;
    if (product_) {
      acc.sum_log_p[0] += std::log(std::max(p.p_static, kMinLogProbability));
      acc.sum_log_p[1] += std::log(std::max(p.p_movable, kMinLogProbability));
      acc.sum_log_p[2] += std::log(std::max(p.p_moving, kMinLogProbability));
    }
  }

  const ScanInput& input_;
  ScanScratch& scratch_;
  const double cell_m_;
  const double inv_cell_;
  const Eigen::Vector3d origin_m_;
  Eigen::Vector3d origin_u_;
  const bool product_;
};

void ScanScratch::MergeFrom(const ScanScratch& other) {
  for (size_t i = 0; i < other.used_; ++i) {
    const Block3& src = *other.blocks_[i];
    Block3* dst = BlockAtGrid(GridIndex(src.coord), src.coord);
    for (size_t l = 0; l < static_cast<size_t>(kBlockCells); ++l) {
      dst->cells[l].misses += src.cells[l].misses;
      dst->cells[l].length_m += src.cells[l].length_m;
      const uint16_t hs = src.hit_slot[l];
      if (hs == ScanBlockUpdate::kNoHit) continue;
      uint16_t& hd = dst->hit_slot[l];
      if (hd == ScanBlockUpdate::kNoHit) {
        hd = static_cast<uint16_t>(dst->hits.size());
        dst->hits.push_back(src.hits[hs]);
        continue;
      }
      ScanAccumulator& d = dst->hits[hd];
      const ScanAccumulator& s = src.hits[hs];
      d.hits += s.hits;
      for (size_t k = 0; k < 3; ++k) {
        d.sum_p[k] += s.sum_p[k];
        d.sum_log_p[k] += s.sum_log_p[k];
      }
    }
  }
  counts_.rays += other.counts_.rays;
  counts_.hits += other.counts_.hits;
  counts_.clipped += other.counts_.clipped;
  counts_.skipped += other.counts_.skipped;
  counts_.steps += other.counts_.steps;
}

void TraceScan(const MapConfig& config, const ScanInput& input, ScanScratch& scratch) {
  TraceScanParallel(config, input, std::span<ScanScratch>(&scratch, 1));
}

void TraceScanParallel(const MapConfig& config, const ScanInput& input,
                       std::span<ScanScratch> scratches) {
  const size_t threads = std::max<size_t>(1, scratches.size());
  std::vector<PreparedRay> rays;
  TraceCounts counts;
  PrepareRays(config, input, rays, counts);
  BlockCoord lo, hi;
  BoundsOf(input.T_map_sensor.translation(), rays, 1.0 / config.voxel_size_m, lo, hi);
  for (size_t t = 0; t < threads; ++t) scratches[t].Reset(lo, hi);
  scratches[0].counts_ = counts;
  const std::span<const PreparedRay> all(rays);
  const auto run = [&](size_t t) {
    const size_t begin = all.size() * t / threads, end = all.size() * (t + 1) / threads;
    ScanTracer(config, input, scratches[t]).Trace(all.subspan(begin, end - begin));
  };
  std::vector<std::thread> workers;
  for (size_t t = 1; t < threads; ++t) workers.emplace_back(run, t);
  run(0);
  for (auto& w : workers) w.join();
  // Ray counts were taken once above; the other scratches only add their steps.
  for (size_t t = 1; t < threads; ++t) scratches[0].MergeFrom(scratches[t]);
}

}  // namespace mapserver::mapping
