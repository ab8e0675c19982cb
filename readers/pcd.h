// Point Cloud Library PCD files (v0.7, also 0.6 headers), without PCL: DATA ascii, binary and
// binary_compressed (LZF), plain or xz-compressed (`.pcd.xz`, detected by magic).
//
// Fields read: x, y, z (required), intensity (also named `i` or `reflectance`, optional), ring
// (optional); each may be F4/F8/U1..U8/I1..I8 with COUNT 1. Other fields are skipped.
// Strictness: a binary body must hold exactly POINTS · point_size bytes after the `DATA` line;
// bytes beyond are ignored (some writers pad), fewer are DATA_LOSS naming the offset.
// Dataset quirks (e.g. the spurious last point of the kitti-tracking PCDs) are not handled here,
// see kitti_tracking.h.
// Thread-safety: plain value types and free functions.
#pragma once

#include <array>
#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

#include "common/scan.h"
#include "common/status.h"

namespace mapserver::readers {

enum class PcdDataFormat { kAscii, kBinary, kBinaryCompressed };

struct PcdField {
  std::string name;
  int size = 4;     // bytes per element: 1, 2, 4 or 8
  char type = 'F';  // F float, U unsigned, I signed
  int count = 1;    // elements per point
  size_t offset = 0;  // byte offset of the field within one point record
};

struct PcdHeader {
  std::string version;
  std::vector<PcdField> fields;
  uint64_t width = 0;
  uint64_t height = 1;
  uint64_t points = 0;
  std::array<double, 7> viewpoint{0, 0, 0, 1, 0, 0, 0};  // tx ty tz qw qx qy qz
  PcdDataFormat data = PcdDataFormat::kBinary;
  size_t point_size = 0;   // bytes per point record
  uint64_t data_offset = 0;  // first byte after the `DATA ...` line
  size_t data_line = 0;      // line number of the `DATA ...` line
};

// Parses the header of a PCD file held in memory. Errors: INVALID_ARGUMENT for a malformed or
// inconsistent header (names line and offset), DATA_LOSS when the file ends inside the header.
StatusOr<PcdHeader> ParsePcdHeader(std::string_view data, const std::string& name);

// Points in the sensor frame [m] as stored; intensity 0 when the file has none; `ring` filled
// when the file has a ring field. sensor_id and timestamp are left empty / 0.
StatusOr<Scan> ParsePcd(std::string_view data, const std::string& name);

// Reads a `.pcd` or `.pcd.xz` file. Errors: NOT_FOUND for a missing file, those of ParsePcd and
// DecompressXz, each naming the path and the byte offset (and line for text).
StatusOr<Scan> ReadPcd(const std::string& path);

// PCD bytes of `scan`: FIELDS x y z intensity (+ ring as U2 when the scan has rings), WIDTH N,
// HEIGHT 1, VIEWPOINT identity.
std::string EncodePcd(const Scan& scan, PcdDataFormat format);

// Writes `scan` as PCD with DATA binary / ascii (floats printed round-trippably) /
// binary_compressed. Errors: UNAVAILABLE on I/O failure.
Status WritePcdBinary(const std::string& path, const Scan& scan);
Status WritePcdAscii(const std::string& path, const Scan& scan);
Status WritePcdBinaryCompressed(const std::string& path, const Scan& scan);

}  // namespace mapserver::readers
