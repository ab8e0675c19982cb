// Key encodings of the storage layer, shared by the in-memory and RocksDB implementations.
//
// Map and robot ids are written length-prefixed (one length byte, then the bytes), so the
// prefix of one map is never a prefix of another's. Integers in keys are big-endian so that
// byte order is numeric order.
//
// Block keys are spatial: map prefix + big-endian 63-bit Morton (z-order) code of the block
// coordinates biased by 2^20 (21 bits per axis, bit 3i+2 = x_i, 3i+1 = y_i, 3i = z_i). Blocks
// close in space are close in key order, and a region query is one range scan
// [Morton(box.min), Morton(box.max)] that jumps over the runs outside the box with BIGMIN
// (Tropf & Herzog 1981), so its cost is about the number of blocks in the box, not in the range.
// Thread-safety: pure functions.
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <string_view>

#include "storage/types.h"

namespace mapserver::storage {

// One length byte, then the id (ids are validated to 1..255 bytes).
void AppendId(std::string& out, std::string_view id);
std::string MapPrefix(std::string_view map_id);
void AppendBigEndian64(std::string& out, uint64_t v);
// Reads 8 big-endian bytes at `at`; nullopt when fewer remain.
std::optional<uint64_t> ReadBigEndian64(std::string_view in, size_t at);

uint64_t MortonOf(const BlockPos& p);
BlockPos PosOfMorton(uint64_t code);
// The smallest Morton code greater than `code` whose block is inside `box`; nullopt if none.
// `code` itself must lie outside the box.
std::optional<uint64_t> NextMortonInBox(uint64_t code, const BlockBox& box);

// The smallest key greater than every key starting with `prefix` ("" when there is none).
std::string PrefixSuccessor(std::string prefix);

}  // namespace mapserver::storage
