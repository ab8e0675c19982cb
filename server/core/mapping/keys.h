// Cell and block coordinates of the sparse map. Map frame (ENU), cell (i,j,k) covers
// [i*s, (i+1)*s) on each axis for voxel size s. A block is kBlockSide^3 cells; block keys
// are the unit of storage and of region queries.
#pragma once

#include <cstddef>
#include <cstdint>

#include "server/core/geometry/ray_tracer.h"

namespace mapserver::mapping {

inline constexpr int kBlockShift = 3;
inline constexpr int kBlockSide = 1 << kBlockShift;  // 8 cells per side
inline constexpr int kBlockCells = kBlockSide * kBlockSide * kBlockSide;  // 512
inline constexpr int kBlockMask = kBlockSide - 1;
inline constexpr size_t kBitmapWords = kBlockCells / 64;

using geometry::CellIndex;

struct BlockCoord {
  int32_t x = 0, y = 0, z = 0;
  bool operator==(const BlockCoord&) const = default;
};

// 21 bits per axis, offset so that negative coordinates pack; covers +-2^20 blocks per axis.
using BlockKey = uint64_t;
inline constexpr int32_t kBlockKeyOffset = 1 << 20;

inline BlockKey PackBlockKey(const BlockCoord& b) {
  return (static_cast<uint64_t>(b.x + kBlockKeyOffset) << 42) |
         (static_cast<uint64_t>(b.y + kBlockKeyOffset) << 21) |
         static_cast<uint64_t>(b.z + kBlockKeyOffset);
}
inline BlockCoord UnpackBlockKey(BlockKey k) {
  constexpr uint64_t m = (uint64_t{1} << 21) - 1;
  return {static_cast<int32_t>((k >> 42) & m) - kBlockKeyOffset,
          static_cast<int32_t>((k >> 21) & m) - kBlockKeyOffset,
          static_cast<int32_t>(k & m) - kBlockKeyOffset};
}
inline bool BlockCoordInKeyRange(const BlockCoord& b) {
  auto ok = [](int32_t v) { return v >= -kBlockKeyOffset && v < kBlockKeyOffset; };
  return ok(b.x) && ok(b.y) && ok(b.z);
}

inline BlockCoord BlockOfCell(const CellIndex& c) {
  return {c.x >> kBlockShift, c.y >> kBlockShift, c.z >> kBlockShift};
}
// Index of a cell inside its block, x fastest.
inline uint32_t LocalIndex(const CellIndex& c) {
  return static_cast<uint32_t>((c.x & kBlockMask) | ((c.y & kBlockMask) << kBlockShift) |
                               ((c.z & kBlockMask) << (2 * kBlockShift)));
}
inline CellIndex CellOfLocal(const BlockCoord& b, uint32_t local) {
  const int32_t l = static_cast<int32_t>(local);
  return {(b.x << kBlockShift) + (l & kBlockMask), (b.y << kBlockShift) + ((l >> kBlockShift) & kBlockMask),
          (b.z << kBlockShift) + ((l >> (2 * kBlockShift)) & kBlockMask)};
}

}  // namespace mapserver::mapping
