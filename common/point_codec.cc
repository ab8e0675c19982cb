#include "common/point_codec.h"

#include <zstd.h>
#include <zstd_errors.h>

#include <algorithm>
#include <bit>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <memory>

namespace mapserver {
namespace {

static_assert(std::endian::native == std::endian::little, "the wire layouts are little-endian");

Status Bad(std::string_view prefix, std::string_view field, const std::string& what) {
  return InvalidArgumentError(std::string(prefix) + std::string(field) + ": " + what);
}

// A number as people write it: 0.0001, 1, 2.5.
std::string Num(double v) {
  char text[32];
  std::snprintf(text, sizeof text, "%g", v);
  return text;
}
std::string Num(float v) { return Num(static_cast<double>(v)); }

bool IsInt16(PointLayout layout) { return layout == PointLayout::kInt16 || layout == PointLayout::kInt16Delta; }

// One context per thread: creating one per frame costs more than compressing a small frame.
struct ZstdContexts {
  std::unique_ptr<ZSTD_CCtx, size_t (*)(ZSTD_CCtx*)> compress{ZSTD_createCCtx(), ZSTD_freeCCtx};
  std::unique_ptr<ZSTD_DCtx, size_t (*)(ZSTD_DCtx*)> decompress{ZSTD_createDCtx(), ZSTD_freeDCtx};
};
ZstdContexts& ThreadZstd() {
  thread_local ZstdContexts contexts;
  return contexts;
}

void StoreU16(char* p, uint16_t v) { std::memcpy(p, &v, sizeof v); }
uint16_t LoadU16(const char* p) {
  uint16_t v;
  std::memcpy(&v, p, sizeof v);
  return v;
}

StatusOr<std::string> EncodeInt16(std::span<const PointXYZI> points, const PointEncoding& encoding,
                                  float* point_step_m, float* intensity_step) {
  double max_abs = 0.0, max_intensity = 0.0;
  for (size_t i = 0; i < points.size(); ++i) {
    const PointXYZI& p = points[i];
    if (!std::isfinite(p.x) || !std::isfinite(p.y) || !std::isfinite(p.z) || !std::isfinite(p.intensity)) {
      return InvalidArgumentError("points[" + std::to_string(i) + "]: non-finite value (NaN or Inf)");
    }
    if (p.intensity < 0.f) {
      return InvalidArgumentError("points[" + std::to_string(i) +
                                  "]: negative intensity; int16 encodings hold 0 and above (use float32)");
    }
    max_abs = std::max({max_abs, std::abs(static_cast<double>(p.x)), std::abs(static_cast<double>(p.y)), std::abs(static_cast<double>(p.z))});
    max_intensity = std::max(max_intensity, static_cast<double>(p.intensity));
  }
  // The step that just holds the farthest coordinate (a hair coarser, so that rounding in
  // float cannot push it past kMaxPointSteps).
  const double needed_step = max_abs / kMaxPointSteps * (1.0 + 1e-6);
  if (needed_step > static_cast<double>(kMaxPointStepM)) {
    return InvalidArgumentError("points: a coordinate of " + Num(max_abs) + " m is beyond the " +
                                Num(kMaxPointSteps * static_cast<double>(kMaxPointStepM)) +
                                " m that int16 encodings hold (use float32)");
  }
  const float step = static_cast<float>(std::max(static_cast<double>(encoding.point_step_m), needed_step));
  const double needed_i_step = max_intensity / kMaxIntensitySteps * (1.0 + 1e-6);
  if (needed_i_step > static_cast<double>(kMaxIntensityStep)) {
    return InvalidArgumentError("points: an intensity of " + Num(max_intensity) +
                                " is beyond what int16 encodings hold (use float32)");
  }
  const float i_step = max_intensity > 0.0 ? static_cast<float>(needed_i_step) : 1.f;
  *point_step_m = step;
  *intensity_step = i_step;

  const bool delta = encoding.layout == PointLayout::kInt16Delta;
  std::string out(points.size() * 8, '\0');
  uint16_t previous[4] = {0, 0, 0, 0};
  const double inv_step = 1.0 / static_cast<double>(step);
  const double inv_i_step = 1.0 / static_cast<double>(i_step);
  for (size_t i = 0; i < points.size(); ++i) {
    const PointXYZI& p = points[i];
    const auto steps = [&](float v) {
      return static_cast<int16_t>(std::clamp<long>(std::lrint(static_cast<double>(v) * inv_step), -kMaxPointSteps, kMaxPointSteps));
    };
    const uint16_t values[4] = {
        static_cast<uint16_t>(steps(p.x)), static_cast<uint16_t>(steps(p.y)), static_cast<uint16_t>(steps(p.z)),
        static_cast<uint16_t>(std::min<long>(std::lrint(static_cast<double>(p.intensity) * inv_i_step), kMaxIntensitySteps))};
    char* rec = out.data() + i * 8;
    for (int k = 0; k < 4; ++k) {
      StoreU16(rec + 2 * k, delta ? static_cast<uint16_t>(values[k] - previous[k]) : values[k]);
      previous[k] = values[k];
    }
  }
  return out;
}

}  // namespace

size_t PointRecordBytes(PointLayout layout) { return IsInt16(layout) ? 8 : 16; }

const std::vector<std::string>& PointEncodingNames() {
  static const std::vector<std::string> names = {"float32", "float32-zstd", "int16", "int16-zstd",
                                                 "int16-delta-zstd"};
  return names;
}

StatusOr<PointEncoding> PointEncodingOfName(std::string_view name) {
  PointEncoding e;
  if (name == "float32" || name == "float32-zstd") {
    e.layout = PointLayout::kFloat32;
  } else if (name == "int16" || name == "int16-zstd") {
    e.layout = PointLayout::kInt16;
  } else if (name == "int16-delta-zstd") {
    e.layout = PointLayout::kInt16Delta;
  } else {
    std::string known;
    for (const std::string& n : PointEncodingNames()) known += (known.empty() ? "" : ", ") + n;
    return InvalidArgumentError("unknown point encoding \"" + std::string(name) + "\" (known: " + known + ")");
  }
  e.compression = name.ends_with("-zstd") ? PointCompression::kZstd : PointCompression::kNone;
  return e;
}

StatusOr<EncodedPoints> EncodePoints(std::span<const PointXYZI> points_sensor, const PointEncoding& encoding) {
  EncodedPoints out;
  out.layout = encoding.layout;
  out.compression = encoding.compression;
  if (encoding.layout != PointLayout::kFloat32 && !IsInt16(encoding.layout)) {
    return InvalidArgumentError("point encoding: unknown layout " + std::to_string(static_cast<int>(encoding.layout)));
  }
  if (encoding.compression != PointCompression::kNone && encoding.compression != PointCompression::kZstd) {
    return InvalidArgumentError("point encoding: unknown compression " +
                                std::to_string(static_cast<int>(encoding.compression)));
  }
  if (encoding.compression == PointCompression::kZstd && (encoding.zstd_level < 1 || encoding.zstd_level > 19)) {
    return InvalidArgumentError("point encoding: zstd_level must be 1..19, got " + std::to_string(encoding.zstd_level));
  }
  std::string records;
  if (encoding.layout == PointLayout::kFloat32) {
    records.resize(points_sensor.size() * sizeof(PointXYZI));
    if (!records.empty()) std::memcpy(records.data(), points_sensor.data(), records.size());
  } else {
    if (!(encoding.point_step_m >= kMinPointStepM && encoding.point_step_m <= kMaxPointStepM)) {
      return InvalidArgumentError("point encoding: point_step_m must be " + Num(kMinPointStepM) + " to " +
                                  Num(kMaxPointStepM) + " m, got " + Num(encoding.point_step_m));
    }
    StatusOr<std::string> quantised = EncodeInt16(points_sensor, encoding, &out.point_step_m, &out.intensity_step);
    if (!quantised.ok()) return quantised.status();
    records = std::move(*quantised);
  }
  if (encoding.compression == PointCompression::kNone) {
    out.bytes = std::move(records);
    return out;
  }
  out.bytes.resize(ZSTD_compressBound(records.size()));
  const size_t n = ZSTD_compressCCtx(ThreadZstd().compress.get(), out.bytes.data(), out.bytes.size(), records.data(),
                                     records.size(), encoding.zstd_level);
  if (ZSTD_isError(n)) return InternalError(std::string("zstd compression failed: ") + ZSTD_getErrorName(n));
  out.bytes.resize(n);
  return out;
}

StatusOr<std::vector<PointXYZI>> DecodePoints(const PointsView& in, size_t point_count, std::string_view prefix) {
  const bool int16 = IsInt16(in.layout);
  if (in.layout != PointLayout::kFloat32 && !int16) {
    return Bad(prefix, "point_encoding", "unknown value " + std::to_string(static_cast<int>(in.layout)));
  }
  if (in.compression != PointCompression::kNone && in.compression != PointCompression::kZstd) {
    return Bad(prefix, "points_compression", "unknown value " + std::to_string(static_cast<int>(in.compression)));
  }
  if (int16) {
    if (!(in.point_step_m >= kMinPointStepM && in.point_step_m <= kMaxPointStepM)) {
      return Bad(prefix, "point_step_m",
                 "required with int16 encodings: " + Num(kMinPointStepM) + " to " +
                     Num(kMaxPointStepM) + " m, got " + Num(in.point_step_m));
    }
    if (!(in.intensity_step > 0.f && in.intensity_step <= kMaxIntensityStep)) {
      return Bad(prefix, "intensity_step",
                 "required with int16 encodings: above 0, at most " + Num(kMaxIntensityStep) + ", got " +
                     Num(in.intensity_step));
    }
  } else {
    if (in.point_step_m != 0.f) return Bad(prefix, "point_step_m", "must be unset with POINT_ENCODING_FLOAT32");
    if (in.intensity_step != 0.f) return Bad(prefix, "intensity_step", "must be unset with POINT_ENCODING_FLOAT32");
  }
  const size_t record = PointRecordBytes(in.layout);
  const size_t expected = point_count * record;
  const std::string per_point =
      " (" + std::to_string(record) + " per point for point_count " + std::to_string(point_count) + ")";

  std::string decompressed;
  std::string_view records = in.bytes;
  if (in.compression == PointCompression::kNone) {
    if (in.bytes.size() != expected) {
      return Bad(prefix, "points",
                 "expected " + std::to_string(expected) + " bytes" + per_point + ", got " + std::to_string(in.bytes.size()));
    }
  } else {
    // The frame header may state its size: refuse a wrong one before decompressing anything.
    const unsigned long long stated = ZSTD_getFrameContentSize(in.bytes.data(), in.bytes.size());
    if (stated == ZSTD_CONTENTSIZE_ERROR) return Bad(prefix, "points", "not a zstd frame");
    if (stated != ZSTD_CONTENTSIZE_UNKNOWN && stated != expected) {
      return Bad(prefix, "points", "zstd frame holds " + std::to_string(stated) + " bytes, expected " +
                                       std::to_string(expected) + per_point);
    }
    // Decompressing into exactly `expected` bytes bounds the work whatever the frame says; one
    // byte more tells a frame that holds more from one that holds exactly that.
    decompressed.resize(expected + 1);
    ZSTD_DCtx* dctx = ThreadZstd().decompress.get();
    const size_t n = ZSTD_decompressDCtx(dctx, decompressed.data(), decompressed.size(), in.bytes.data(), in.bytes.size());
    if (ZSTD_isError(n)) {
      if (ZSTD_getErrorCode(n) == ZSTD_error_dstSize_tooSmall) {
        return Bad(prefix, "points", "zstd data decompresses to more than " + std::to_string(expected) + " bytes" + per_point);
      }
      return Bad(prefix, "points", std::string("zstd data does not decompress: ") + ZSTD_getErrorName(n));
    }
    if (n != expected) {
      return Bad(prefix, "points", "zstd data decompresses to " + std::to_string(n) + " bytes, expected " +
                                       std::to_string(expected) + per_point);
    }
    records = std::string_view(decompressed.data(), n);
  }

  std::vector<PointXYZI> points(point_count);
  if (!int16) {
    if (expected > 0) std::memcpy(points.data(), records.data(), expected);
    for (size_t i = 0; i < point_count; ++i) {
      const PointXYZI& p = points[i];
      if (!std::isfinite(p.x) || !std::isfinite(p.y) || !std::isfinite(p.z) || !std::isfinite(p.intensity)) {
        return Bad(prefix, "points[" + std::to_string(i) + "]", "non-finite value (NaN or Inf)");
      }
    }
    return points;
  }
  // Int16 values times a step in range are always finite.
  const bool delta = in.layout == PointLayout::kInt16Delta;
  uint16_t value[4] = {0, 0, 0, 0};
  const char* data = records.data();
  for (size_t i = 0; i < point_count; ++i) {
    const char* rec = data + i * 8;
    for (int k = 0; k < 4; ++k) {
      const uint16_t v = LoadU16(rec + 2 * k);
      value[k] = delta ? static_cast<uint16_t>(value[k] + v) : v;
    }
    PointXYZI& p = points[i];
    p.x = static_cast<float>(static_cast<int16_t>(value[0])) * in.point_step_m;
    p.y = static_cast<float>(static_cast<int16_t>(value[1])) * in.point_step_m;
    p.z = static_cast<float>(static_cast<int16_t>(value[2])) * in.point_step_m;
    p.intensity = static_cast<float>(value[3]) * in.intensity_step;
  }
  return points;
}

}  // namespace mapserver
