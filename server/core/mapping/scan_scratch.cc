#include "server/core/mapping/scan_scratch.h"

#include <algorithm>
#include <array>
#include <bit>
#include <cmath>
#include <cstring>
#include <limits>
#include <thread>

#if defined(__SSE2__)
#include <emmintrin.h>
#endif

namespace mapserver::mapping {
namespace {

// One ray to trace: a point's ray, or (RayTracing::kEndCell) a bundle of the rays of one scan that
// end in the same cell, traced to the mean of their end points.
struct PreparedRay {
  Eigen::Vector3d end_m;
  // kEveryRay: the point's index. kEndCell: where the bundle's points start in `members`.
  uint32_t first = 0;
  uint32_t count = 1;  // rays in the bundle
  bool hit = false;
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
      rays.push_back({origin + R * d * (config.max_range_m / range), static_cast<uint32_t>(i), 1, false});
    } else {
      ++counts.hits;
      rays.push_back({origin + R * d, static_cast<uint32_t>(i), 1, true});
    }
  }
}

// Open-addressing table from (end cell, hit) to a bundle index, for one scan. Keys pack 21 bits of
// each cell index: cells of one scan lie within max range (at most 1000 m, voxels of at least
// 0.01 m, so within 2^17 cells) of the sensor, hence no two of them share a key. The slot keeps
// the 4 x 4 x 4 cells of a sub-block side by side, so that the end cells of neighbouring rays
// share cache lines: the table is far larger than the caches and this lookup is what bundling
// costs.
class EndCellTable {
 public:
  static constexpr uint32_t kEmpty = 0xFFFFFFFFu;

  explicit EndCellTable(size_t expected) { Reset(expected); }

  size_t MemoryBytes() const { return keys_.capacity() * sizeof(uint64_t) + values_.capacity() * sizeof(uint32_t); }

  // Empty, sized for `expected` entries (the memory of earlier scans reused).
  void Reset(size_t expected) {
    Resize(std::bit_ceil(std::max<size_t>(256, 2 * expected)));
    size_ = 0;
  }

  // The bundle of (cell, hit), or kEmpty after inserting `next` for it.
  uint32_t FindOrInsert(const CellIndex& c, bool hit, uint32_t next) {
    const uint64_t key = Key(c, hit);
    for (size_t slot = SlotOfKey(key);; slot = (slot + 1) & mask_) {
      if (values_[slot] == kEmpty) {
        keys_[slot] = key;
        values_[slot] = next;
        if (++size_ * 2 > keys_.size()) Grow();
        return kEmpty;
      }
      if (keys_[slot] == key) return values_[slot];
    }
  }

 private:
  static uint64_t Key(const CellIndex& c, bool hit) {
    constexpr uint64_t m = (uint64_t{1} << 21) - 1;
    return (static_cast<uint64_t>(hit) << 63) | ((static_cast<uint64_t>(c.x) & m) << 42) |
           ((static_cast<uint64_t>(c.y) & m) << 21) | (static_cast<uint64_t>(c.z) & m);
  }
  // From the key alone (so that Grow can re-place entries): 21-bit indices, sign-extended.
  size_t SlotOfKey(uint64_t key) const {
    constexpr uint64_t m = (uint64_t{1} << 21) - 1;
    const auto sext = [](uint64_t v) { return static_cast<int32_t>(static_cast<uint32_t>(v << 11)) >> 11; };
    const CellIndex c{sext((key >> 42) & m), sext((key >> 21) & m), sext(key & m)};
    uint64_t h = static_cast<uint64_t>(static_cast<uint32_t>(c.x >> 2)) * 0x9E3779B97F4A7C15ull;
    h ^= static_cast<uint64_t>(static_cast<uint32_t>(c.y >> 2)) * 0xC2B2AE3D27D4EB4Full;
    h ^= static_cast<uint64_t>(static_cast<uint32_t>(c.z >> 2)) * 0x165667B19E3779F9ull;
    h ^= h >> 32;
    const auto local = static_cast<uint64_t>((c.x & 3) | ((c.y & 3) << 2) | ((c.z & 3) << 4));
    return static_cast<size_t>((h << 6) | local) & mask_;
  }
  void Resize(size_t capacity) {
    keys_.assign(capacity, 0);
    values_.assign(capacity, kEmpty);
    mask_ = capacity - 1;
  }
  void Grow() {
    std::vector<uint64_t> keys = std::move(keys_);
    std::vector<uint32_t> values = std::move(values_);
    Resize(2 * keys.size());
    for (size_t i = 0; i < keys.size(); ++i) {
      if (values[i] == kEmpty) continue;
      size_t slot = SlotOfKey(keys[i]);
      while (values_[slot] != kEmpty) slot = (slot + 1) & mask_;
      keys_[slot] = keys[i];
      values_[slot] = values[i];
    }
  }

  std::vector<uint64_t> keys_;
  std::vector<uint32_t> values_;
  size_t mask_ = 0;
  size_t size_ = 0;
};

struct Bundle {
  Eigen::Vector3d sum_m = Eigen::Vector3d::Zero();
  Eigen::Vector3d first_end_m = Eigen::Vector3d::Zero();
  CellIndex cell;
  uint32_t count = 0;
  uint32_t first = 0;
  bool hit = false;
};

}  // namespace

struct ScanScratch::TraceBuffers {
  std::vector<PreparedRay> rays, bundled;
  std::vector<uint32_t> members, bundle_of, filled;
  std::vector<Bundle> bundles;
  EndCellTable table{0};

  size_t MemoryBytes() const {
    return sizeof(*this) + (rays.capacity() + bundled.capacity()) * sizeof(PreparedRay) +
           (members.capacity() + bundle_of.capacity() + filled.capacity()) * sizeof(uint32_t) +
           bundles.capacity() * sizeof(Bundle) + table.MemoryBytes();
  }
};

ScanScratch::ScanScratch() = default;
ScanScratch::~ScanScratch() = default;
ScanScratch::ScanScratch(ScanScratch&&) noexcept = default;
ScanScratch& ScanScratch::operator=(ScanScratch&&) noexcept = default;

namespace {

// Groups `buffers.rays` by (end cell, hit) into bundles, in the order each bundle's first ray
// comes; afterwards `buffers.rays` holds the bundles and `buffers.members` their points.
void BundleByEndCell(double inv_cell, ScanScratch::TraceBuffers& buffers) {
  constexpr uint32_t kNone = EndCellTable::kEmpty;
  std::vector<PreparedRay>& rays = buffers.rays;
  std::vector<uint32_t>& members = buffers.members;
  const size_t n = rays.size();
  EndCellTable& table = buffers.table;
  table.Reset(n / 4);
  std::vector<Bundle>& bundles = buffers.bundles;
  bundles.clear();
  bundles.reserve(n / 2 + 1);
  std::vector<uint32_t>& bundle_of = buffers.bundle_of;
  bundle_of.resize(n);
  // Neighbouring points of a scan (one ring, next azimuth) often end in the same cell: the last
  // bundle is checked before the table.
  CellIndex last_cell;
  bool last_hit = false;
  uint32_t last = kNone;
  for (size_t i = 0; i < n; ++i) {
    const PreparedRay& r = rays[i];
    const CellIndex c = geometry::CellOf(r.end_m, inv_cell);
    if (last == kNone || c != last_cell || r.hit != last_hit) {
      const auto next = static_cast<uint32_t>(bundles.size());
      last = table.FindOrInsert(c, r.hit, next);
      if (last == kNone) {
        last = next;
        bundles.push_back({Eigen::Vector3d::Zero(), r.end_m, c, 0, 0, r.hit});
      }
      last_cell = c;
      last_hit = r.hit;
    }
    Bundle& b = bundles[last];
    b.sum_m += r.end_m;
    ++b.count;
    bundle_of[i] = last;
  }
  uint32_t next = 0;
  for (Bundle& b : bundles) {
    b.first = next;
    next += b.count;
  }
  members.resize(n);
  std::vector<uint32_t>& filled = buffers.filled;
  filled.assign(bundles.size(), 0);
  for (size_t i = 0; i < n; ++i) {
    const uint32_t g = bundle_of[i];
    members[bundles[g].first + filled[g]++] = rays[i].first;
  }
  std::vector<PreparedRay>& out = buffers.bundled;
  out.resize(bundles.size());
  for (size_t g = 0; g < bundles.size(); ++g) {
    const Bundle& b = bundles[g];
    // The mean of points in one (convex) cell lies in it, but for rounding at the cell's border,
    // where the first end point stands in. A bundle of one is its ray exactly.
    Eigen::Vector3d end_m = b.first_end_m;
    if (b.count > 1) {
      const Eigen::Vector3d mean_m = b.sum_m / static_cast<double>(b.count);
      if (geometry::CellOf(mean_m, inv_cell) == b.cell) end_m = mean_m;
    }
    out[g] = {end_m, b.first, b.count, b.hit};
  }
  std::swap(rays, out);  // both keep their capacity for the next scan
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

// Cells with misses (misses > 0) or a hit. Runs over every cell of every touched block, after the
// tracing: SSE2 (every x86-64) takes 8 cells per step, the same test as the portable loop.
std::array<uint64_t, kBitmapWords> ScanScratch::TouchedCells(const Block3& b) {
  std::array<uint64_t, kBitmapWords> touched{};
#if defined(__SSE2__)
  static_assert(sizeof(MissAccumulator) == 2 * sizeof(float));
  const auto* cells = reinterpret_cast<const float*>(b.cells.data());  // misses, length, ...
  const __m128 zero = _mm_setzero_ps();
  const __m128i no_hit = _mm_set1_epi16(static_cast<int16_t>(ScanBlockUpdate::kNoHit));
  for (size_t w = 0; w < kBitmapWords; ++w) {
    uint64_t bits = 0;
    for (size_t j = 0; j < 64; j += 8) {
      const size_t l = w * 64 + j;
      const float* c = cells + 2 * l;
      const __m128 m03 = _mm_shuffle_ps(_mm_loadu_ps(c), _mm_loadu_ps(c + 4), _MM_SHUFFLE(2, 0, 2, 0));
      const __m128 m47 = _mm_shuffle_ps(_mm_loadu_ps(c + 8), _mm_loadu_ps(c + 12), _MM_SHUFFLE(2, 0, 2, 0));
      const auto missed = static_cast<uint32_t>(_mm_movemask_ps(_mm_cmpgt_ps(m03, zero)) |
                                                (_mm_movemask_ps(_mm_cmpgt_ps(m47, zero)) << 4));
      const __m128i slots = _mm_loadu_si128(reinterpret_cast<const __m128i*>(b.hit_slot.data() + l));
      const __m128i empty = _mm_packs_epi16(_mm_cmpeq_epi16(slots, no_hit), _mm_setzero_si128());
      const auto hit = ~static_cast<uint32_t>(_mm_movemask_epi8(empty)) & 0xFFu;
      bits |= static_cast<uint64_t>(missed | hit) << j;
    }
    touched[w] = bits;
  }
#else
  for (size_t l = 0; l < static_cast<size_t>(kBlockCells); ++l) {
    if (b.cells[l].misses > 0.f || b.hit_slot[l] != ScanBlockUpdate::kNoHit) {
      touched[l >> 6] |= uint64_t{1} << (l & 63);
    }
  }
#endif
  return touched;
}

ScanBlockUpdate ScanScratch::UpdateOfBlock(size_t i) const {
  const Block3& b = *blocks_[i];
  ScanBlockUpdate u;
  u.cells = b.cells.data();
  u.hit_slot = b.hit_slot.data();
  u.hits = b.hits;
  u.touched = TouchedCells(b);
  return u;
}

size_t ScanScratch::MemoryBytes() const {
  size_t bytes = sizeof(*this) + grid_.capacity() * sizeof(uint32_t);
  for (const auto& b : blocks_) bytes += sizeof(Block3) + b->hits.capacity() * sizeof(ScanAccumulator);
  if (trace_buffers_) bytes += trace_buffers_->MemoryBytes();
  return bytes;
}

// Traces rays into one scratch. The traversal is Algorithm 1 (incremental per-axis border
// parameters, all tied axes stepping at once through edges and corners) with the block and the
// in-block index carried along incrementally, so a step costs a few compares and two adds; it
// visits exactly the cells of geometry::TraceRay (tested in scan_scratch_test.cc).
class ScanTracer {
 public:
  // `members`: the point indices of the bundles (empty when every ray is traced on its own).
  ScanTracer(const MapConfig& config, const ScanInput& input, std::span<const uint32_t> members,
             ScanScratch& scratch)
      : input_(input),
        members_(members),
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
    // Every cell before the end counts each ray of the bundle as a miss with the same length.
    const double weight = static_cast<double>(ray.count);
    const auto weight_f = static_cast<float>(ray.count);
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
        m.misses += weight_f;
        m.length_m += static_cast<float>(len * weight);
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
      m0.misses += weight_f;
      m0.length_m += static_cast<float>(t_exit * weight);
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
      cells[l].misses += weight_f;
      cells[l].length_m += static_cast<float>((length_m - t_entry) * weight);
      return;
    }
    uint16_t& slot = blk->hit_slot[l];
    if (slot == ScanBlockUpdate::kNoHit) {
      slot = static_cast<uint16_t>(blk->hits.size());
      blk->hits.emplace_back();
    }
    ScanAccumulator& acc = blk->hits[slot];
    if (members_.empty()) {
      AddHit(acc, ray.first);
    } else {
      for (uint32_t k = 0; k < ray.count; ++k) AddHit(acc, members_[ray.first + k]);
    }
  }

  void AddHit(ScanAccumulator& acc, uint32_t point) const {
    const DynamicProbabilities p =
        input_.probabilities.empty() ? DynamicProbabilities{} : input_.probabilities[point];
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
  const std::span<const uint32_t> members_;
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
  counts_.traced += other.counts_.traced;
  counts_.steps += other.counts_.steps;
}

void TraceScan(const MapConfig& config, const ScanInput& input, ScanScratch& scratch) {
  TraceScanParallel(config, input, std::span<ScanScratch>(&scratch, 1));
}

void TraceScanParallel(const MapConfig& config, const ScanInput& input,
                       std::span<ScanScratch> scratches) {
  const size_t threads = std::max<size_t>(1, scratches.size());
  std::unique_ptr<ScanScratch::TraceBuffers>& buffers = scratches[0].trace_buffers_;
  if (!buffers) buffers = std::make_unique<ScanScratch::TraceBuffers>();
  std::vector<PreparedRay>& rays = buffers->rays;
  std::vector<uint32_t>& members = buffers->members;
  TraceCounts counts;
  PrepareRays(config, input, rays, counts);
  members.clear();
  if (config.ray_tracing == RayTracing::kEndCell) BundleByEndCell(1.0 / config.voxel_size_m, *buffers);
  counts.traced = rays.size();
  BlockCoord lo, hi;
  BoundsOf(input.T_map_sensor.translation(), rays, 1.0 / config.voxel_size_m, lo, hi);
  for (size_t t = 0; t < threads; ++t) scratches[t].Reset(lo, hi);
  scratches[0].counts_ = counts;
  const std::span<const PreparedRay> all(rays);
  const auto run = [&](size_t t) {
    const size_t begin = all.size() * t / threads, end = all.size() * (t + 1) / threads;
    ScanTracer(config, input, members, scratches[t]).Trace(all.subspan(begin, end - begin));
  };
  std::vector<std::thread> workers;
  for (size_t t = 1; t < threads; ++t) workers.emplace_back(run, t);
  run(0);
  for (auto& w : workers) w.join();
  // Ray counts were taken once above; the other scratches only add their steps.
  for (size_t t = 1; t < threads; ++t) scratches[0].MergeFrom(scratches[t]);
}

}  // namespace mapserver::mapping
