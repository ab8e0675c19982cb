// The wire layouts of a scan's points (ScanFrame.points, ingest.proto): float32 records of 16
// bytes, or int16 records of 8 bytes quantised with a per-frame step (optionally delta coded
// along the scan order), each optionally compressed as one zstd frame. The client encodes, the
// server decodes and validates; the scan log keeps the encoded bytes as they arrived.
// All layouts are little-endian (static_assert in the .cc).
// Thread-safety: pure functions (zstd contexts are kept per thread).
#pragma once

#include <cstddef>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include "common/scan.h"
#include "common/status.h"

namespace mapserver {

// ScanFrame.point_encoding (the same numbers as the proto enum).
enum class PointLayout : int {
  kFloat32 = 0,     // float32 x_m, y_m, z_m, intensity
  kInt16 = 1,       // int16 x, y, z in steps of point_step_m; uint16 intensity in intensity_step
  kInt16Delta = 2,  // kInt16, each record after the first minus the one before (mod 2^16)
};

// ScanFrame.points_compression (the same numbers as the proto enum).
enum class PointCompression : int {
  kNone = 0,
  kZstd = 1,
};

// Bytes of one record of `layout` before compression: 16 (float32) or 8 (int16).
size_t PointRecordBytes(PointLayout layout);

// Ranges of ScanFrame.point_step_m [m] and intensity_step (int16 layouts).
inline constexpr float kMinPointStepM = 1e-4f;
inline constexpr float kMaxPointStepM = 1.f;
inline constexpr float kMaxIntensityStep = 1e6f;
// The largest |x|, |y|, |z| and intensity of an int16 record, in steps.
inline constexpr int kMaxPointSteps = 32767;
inline constexpr int kMaxIntensitySteps = 65535;

// How the client encodes a scan's points.
struct PointEncoding {
  PointLayout layout = PointLayout::kInt16Delta;
  PointCompression compression = PointCompression::kZstd;
  // zstd level, 1 (fastest) to 19; used with kZstd only.
  int zstd_level = 1;
  // int16 layouts: the finest step of x, y, z [m], kMinPointStepM..kMaxPointStepM. A frame with
  // a coordinate beyond kMaxPointSteps steps gets the coarser step that just holds it (the
  // frame's point_step_m says which); 0.004 holds +-131 m.
  float point_step_m = 0.004f;
};

// The names of the client's encodings (mapctl replay --point-encoding), each a PointEncoding
// with the defaults above: "float32" (today's frames), "float32-zstd", "int16", "int16-zstd",
// "int16-delta-zstd" (the default: kInt16Delta + kZstd level 1).
const std::vector<std::string>& PointEncodingNames();
// INVALID_ARGUMENT for a name not in PointEncodingNames().
StatusOr<PointEncoding> PointEncodingOfName(std::string_view name);
inline constexpr std::string_view kDefaultPointEncodingName = "int16-delta-zstd";

// The encoded points and what ScanFrame must say about them.
struct EncodedPoints {
  PointLayout layout = PointLayout::kFloat32;
  PointCompression compression = PointCompression::kNone;
  float point_step_m = 0.f;    // 0 with kFloat32
  float intensity_step = 0.f;  // 0 with kFloat32
  std::string bytes;           // ScanFrame.points
};

// Encodes `points_sensor`. kFloat32 keeps the values exactly. Int16 layouts round x, y, z to
// the frame's point_step_m (error at most half a step) and the intensity to intensity_step =
// the frame's largest intensity / 65535 (1 when all are 0). INVALID_ARGUMENT for an encoding
// out of range, a non-finite value or, with int16 layouts, a negative intensity or a coordinate
// beyond kMaxPointSteps * kMaxPointStepM (names the point index: "points[i]").
StatusOr<EncodedPoints> EncodePoints(std::span<const PointXYZI> points_sensor, const PointEncoding& encoding);

// What the server received: the fields of ScanFrame that describe `points`.
struct PointsView {
  std::string_view bytes;
  PointLayout layout = PointLayout::kFloat32;
  PointCompression compression = PointCompression::kNone;
  float point_step_m = 0.f;
  float intensity_step = 0.f;
};

// Decodes `point_count` points (the caller bounds point_count: never more than point_count
// records are decompressed). INVALID_ARGUMENT naming `field_prefix` + the field
// ("points", "point_step_m", "intensity_step", "point_encoding", "points_compression") for:
// an unknown layout or compression; a step out of range with int16 layouts, or a step given
// with kFloat32; uncompressed bytes not exactly point_count records; zstd data that is not a
// zstd frame, does not decompress, or decompresses to anything but exactly point_count records;
// a non-finite value (float32; names the point index "points[i]").
StatusOr<std::vector<PointXYZI>> DecodePoints(const PointsView& encoded, size_t point_count,
                                              std::string_view field_prefix = "");

}  // namespace mapserver
