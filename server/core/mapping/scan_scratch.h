// Per-scan accumulation of ray-traced misses and endpoint hits, block by block, before they are
// committed to a map (ch. 7.3.3: all measurements of one scan in one cell become one merged
// histogram). Tracing a scan reads nothing of the map, so many scans can be traced at once on
// different threads; only the commit is serialised.
// Thread-safety: one thread at a time per ScanScratch.
#pragma once

#include <Eigen/Core>
#include <array>
#include <cstdint>
#include <memory>
#include <span>
#include <vector>

#include "common/dynamic_probabilities.h"
#include "server/core/mapping/block.h"
#include "server/core/mapping/keys.h"
#include "common/pose.h"
#include "common/scan.h"

namespace mapserver::mapping {

struct ScanInput {
  std::span<const PointXYZI> points_sensor;
  // One entry per point; empty means every point is static with certainty.
  std::span<const DynamicProbabilities> probabilities;
  Transform3d T_map_sensor = Transform3d::Identity();
};

struct TraceCounts {
  size_t rays = 0;     // rays traced (hits + clipped)
  size_t hits = 0;     // rays that ended in a hit
  size_t clipped = 0;  // rays longer than max range: misses only
  size_t skipped = 0;  // non-finite points or points closer than min range
  size_t traced = 0;   // paths traced: rays, or bundles of rays (RayTracing::kEndCell)
  size_t steps = 0;    // cell visits along all traced paths
};

class ScanScratch {
 public:
  ScanScratch();
  ~ScanScratch();
  ScanScratch(const ScanScratch&) = delete;
  ScanScratch& operator=(const ScanScratch&) = delete;
  ScanScratch(ScanScratch&&) noexcept;
  ScanScratch& operator=(ScanScratch&&) noexcept;

  // Blocks touched by the traced scan, in the order they were first touched.
  size_t block_count() const { return used_; }
  const TraceCounts& counts() const { return counts_; }
  BlockCoord CoordOfBlock(size_t i) const { return blocks_[i]->coord; }
  // What the scan did to touched block i (valid until the scratch is reused).
  ScanBlockUpdate UpdateOfBlock(size_t i) const;
  // Bytes held for reuse (transient, not part of any map).
  size_t MemoryBytes() const;

  // The tracing's own buffers (prepared rays, bundles, the end-cell table; scan_scratch.cc), kept
  // in the first scratch of TraceScanParallel for the next scan: allocated per scan, their ~10 MB
  // were page-faulted in anew every time.
  struct TraceBuffers;

 private:
  friend class ScanTracer;
  friend void TraceScanParallel(const MapConfig&, const ScanInput&, std::span<ScanScratch>);

  struct Block3 {
    BlockCoord coord;
    std::array<MissAccumulator, kBlockCells> cells;
    std::array<uint16_t, kBlockCells> hit_slot;
    std::vector<ScanAccumulator> hits;
  };

  static std::array<uint64_t, kBitmapWords> TouchedCells(const Block3& b);
  void Reset(const BlockCoord& lo, const BlockCoord& hi);
  size_t GridIndex(const BlockCoord& b) const {
    return static_cast<size_t>(b.x - grid_lo_.x) +
           grid_stride_[1] * static_cast<size_t>(b.y - grid_lo_.y) +
           grid_stride_[2] * static_cast<size_t>(b.z - grid_lo_.z);
  }
  // The scratch block at dense grid index gi (allocated on first touch).
  Block3* BlockAtGrid(size_t gi, const BlockCoord& b) {
    const uint32_t slot = grid_[gi];
    return slot != 0 ? blocks_[slot - 1].get() : NewBlockAtGrid(gi, b);
  }
  Block3* NewBlockAtGrid(size_t gi, const BlockCoord& b);
  void MergeFrom(const ScanScratch& other);

  std::vector<std::unique_ptr<Block3>> blocks_;  // [0, used_) in use, the rest pooled
  size_t used_ = 0;
  // Dense index over the scan's block bounding box: 0 = untouched, else 1 + index in blocks_.
  std::vector<uint32_t> grid_;
  BlockCoord grid_lo_;
  std::array<size_t, 3> grid_stride_{};
  TraceCounts counts_;
  std::unique_ptr<TraceBuffers> trace_buffers_;
};

// Traces every point of `input` from the sensor origin (Algorithm 1, ch. 7.3.3.1), accumulating a
// miss and the travelled length in every cell before the endpoint and a hit in the endpoint cell;
// rays beyond max range are clipped there and give misses only (DESIGN §5.1). With
// RayTracing::kEndCell the rays ending in one cell are traced as one bundle (map_config.h).
void TraceScan(const MapConfig& config, const ScanInput& input, ScanScratch& scratch);
// The same with one thread per scratch (scratches.size() threads); the result is in scratches[0].
void TraceScanParallel(const MapConfig& config, const ScanInput& input,
                       std::span<ScanScratch> scratches);

}  // namespace mapserver::mapping
