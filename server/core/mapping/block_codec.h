// Binary encoding of one Block: the unit that storage/ persists (DESIGN §7).
//
// Format v1 (little-endian throughout; floats and doubles as their IEEE-754 bits, so every cell,
// compact or rich, round-trips bit-exactly):
//   u8  format (= kBlockFormatV1)
//   i32 bx, by, bz              block coordinates
//   u64 version                 map version of the block's last change
//   u32 last_scan               scan index of the block's last change
//   u64 known[8]                bitmap of known cells (local index, x fastest)
//   u32 known_count             popcount of the bitmap (a cross-check)
//   per known cell, in local index order:
//     u8 tag: 0 = compact  -> f32 length_m, u16 misses, u16 scans
//             1 = rich     -> u32 older.count, f64 older.sum_z[4], f64 older.sum_entropy,
//                             f32 totals {hits, misses, static_weight, length_m},
//                             u32 last_break_scan, u8 n,
//                             n x {f32 z[4], f32 entropy}, n x {f32 hits, misses,
//                             static_weight, length_m, u32 scan}
//   u32 crc32 (IEEE) of every byte before it
// Thread-safety: free functions; EncodeBlock needs the block's lock held (shared suffices).
#pragma once

#include <cstdint>
#include <memory>
#include <string>
#include <string_view>

#include "server/core/mapping/block.h"
#include "server/core/mapping/map_config.h"
#include "common/status.h"

namespace mapserver::mapping {

inline constexpr uint8_t kBlockFormatV1 = 1;

// The exact state of `block` (cells, version, last scan) in format v1.
std::string EncodeBlock(const Block& block);

// Rebuilds a block from EncodeBlock's bytes. Estimates of the result equal those of the encoded
// block under the same `config`. Errors: DATA_LOSS for truncated or corrupted bytes (bad
// checksum, unknown format or cell tag, inconsistent counts, a rich window longer than
// `config.break_window`, a non-finite value, or a negative count, weight, length or
// probability), naming the byte offset.
StatusOr<std::unique_ptr<Block>> DecodeBlock(std::string_view bytes, const MapConfig& config);

// The header fields only (format, coordinates, version, last scan), checked against the
// checksum; cheaper than DecodeBlock when only the version is needed.
struct BlockHeader {
  BlockCoord coord;
  uint64_t version = 0;
  uint32_t last_scan = 0;
};
StatusOr<BlockHeader> DecodeBlockHeader(std::string_view bytes);

}  // namespace mapserver::mapping
