// The binary layout of `mapserver.v1.PackedCells.data` (proto/mapserver/v1/common.proto), and
// its encoder and decoder. Header-only and free of protobuf, so that the server (which encodes)
// and the client (which decodes) share this one definition of the layout.
//
// Layout: `count` records of kPackedCellBytes = 32 bytes, little-endian, no padding, no header:
//
//   offset  0  float32  center_x_m       cell center in the map frame [m]
//   offset  4  float32  center_y_m
//   offset  8  float32  center_z_m
//   offset 12  float32  reflectance      probability that the cell reflects a beam, in [0, 1]
//   offset 16  float32  p_static         probabilities of the dynamic object types among the
//   offset 20  float32  p_movable        hits since the cell's last break point (sum to 1)
//   offset 24  float32  p_moving
//   offset 28  uint32   last_break_scan  map-wide index of the scan at which the cell last
//                                        reset (break point, thesis ch. 7.3.3.2); 0 if never
//
// The byte order is explicit (not the host's), so the format is the same on every machine.
// Thread-safety: free functions and a plain value type.
#pragma once

#include <bit>
#include <cstddef>
#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

#include "common/status.h"

namespace mapserver {

inline constexpr size_t kPackedCellBytes = 32;

// One cell of a region answer, a BlockChange or an export (the fields of the layout above).
struct PackedCell {
  float center_x_m = 0.f;
  float center_y_m = 0.f;
  float center_z_m = 0.f;
  float reflectance = 0.f;
  float p_static = 0.f;
  float p_movable = 0.f;
  float p_moving = 0.f;
  uint32_t last_break_scan = 0;

  bool operator==(const PackedCell&) const = default;
};

namespace packed_cells_internal {

inline void StoreU32Le(uint32_t value, char* out) {
  for (int i = 0; i < 4; ++i) out[i] = static_cast<char>((value >> (8 * i)) & 0xffu);
}

inline uint32_t LoadU32Le(const char* in) {
  uint32_t value = 0;
  for (int i = 0; i < 4; ++i) {
    value |= static_cast<uint32_t>(static_cast<unsigned char>(in[i])) << (8 * i);
  }
  return value;
}

inline void StoreF32Le(float value, char* out) { StoreU32Le(std::bit_cast<uint32_t>(value), out); }
inline float LoadF32Le(const char* in) { return std::bit_cast<float>(LoadU32Le(in)); }

}  // namespace packed_cells_internal

// Appends the 32-byte record of `cell` to `out`.
inline void AppendPackedCell(const PackedCell& cell, std::string* out) {
  using namespace packed_cells_internal;
  char record[kPackedCellBytes];
  StoreF32Le(cell.center_x_m, record + 0);
  StoreF32Le(cell.center_y_m, record + 4);
  StoreF32Le(cell.center_z_m, record + 8);
  StoreF32Le(cell.reflectance, record + 12);
  StoreF32Le(cell.p_static, record + 16);
  StoreF32Le(cell.p_movable, record + 20);
  StoreF32Le(cell.p_moving, record + 24);
  StoreU32Le(cell.last_break_scan, record + 28);
  out->append(record, kPackedCellBytes);
}

// The `data` bytes of `cells` (count = cells.size()).
inline std::string EncodePackedCells(const std::vector<PackedCell>& cells) {
  std::string data;
  data.reserve(cells.size() * kPackedCellBytes);
  for (const PackedCell& cell : cells) AppendPackedCell(cell, &data);
  return data;
}

// The cells of `data`, which must hold exactly `count` records. Values are returned as stored
// (no range checks: the server is trusted for those). Errors: DATA_LOSS when the size is not
// 32 * count, naming both.
inline StatusOr<std::vector<PackedCell>> DecodePackedCells(std::string_view data, uint64_t count) {
  using namespace packed_cells_internal;
  if (count > data.size() / kPackedCellBytes || data.size() != count * kPackedCellBytes) {
    return DataLossError("cells.data: expected 32 * count = 32 * " + std::to_string(count) +
                         " bytes, got " + std::to_string(data.size()));
  }
  std::vector<PackedCell> cells(static_cast<size_t>(count));
  for (size_t i = 0; i < cells.size(); ++i) {
    const char* record = data.data() + i * kPackedCellBytes;
    PackedCell& cell = cells[i];
    cell.center_x_m = LoadF32Le(record + 0);
    cell.center_y_m = LoadF32Le(record + 4);
    cell.center_z_m = LoadF32Le(record + 8);
    cell.reflectance = LoadF32Le(record + 12);
    cell.p_static = LoadF32Le(record + 16);
    cell.p_movable = LoadF32Le(record + 20);
    cell.p_moving = LoadF32Le(record + 24);
    cell.last_break_scan = LoadU32Le(record + 28);
  }
  return cells;
}

}  // namespace mapserver
