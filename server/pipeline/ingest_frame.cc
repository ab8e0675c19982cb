#include "server/pipeline/ingest_frame.h"

#include <cmath>
#include <string>

#include "common/packed_probabilities.h"
#include "common/point_codec.h"
#include "proto/convert.h"

namespace mapserver::pipeline {
namespace {

Status Bad(const std::string& field, const std::string& what) {
  return InvalidArgumentError("frame." + field + ": " + what);
}

static_assert(static_cast<int>(v1::POINT_ENCODING_FLOAT32) == static_cast<int>(PointLayout::kFloat32) &&
              static_cast<int>(v1::POINT_ENCODING_INT16) == static_cast<int>(PointLayout::kInt16) &&
              static_cast<int>(v1::POINT_ENCODING_INT16_DELTA) == static_cast<int>(PointLayout::kInt16Delta));
static_assert(static_cast<int>(v1::POINT_COMPRESSION_NONE) == static_cast<int>(PointCompression::kNone) &&
              static_cast<int>(v1::POINT_COMPRESSION_ZSTD) == static_cast<int>(PointCompression::kZstd));

StatusOr<std::vector<PointXYZI>> DecodePoints(const v1::ScanFrame& f, const FrameLimits& limits) {
  const uint32_t n = f.point_count();
  if (n == 0) return Bad("point_count", "must be > 0");
  if (n > limits.max_points_per_frame) {
    return Bad("point_count", std::to_string(n) + " exceeds the limit of " +
                                  std::to_string(limits.max_points_per_frame) + " points per frame");
  }
  if (!f.rings().empty() && f.rings().size() != static_cast<size_t>(n) * 2) {
    return Bad("rings", "expected empty or " + std::to_string(static_cast<size_t>(n) * 2) + " bytes, got " +
                            std::to_string(f.rings().size()));
  }
  // The proto enums' numbers are those of common/'s (unknown ones are refused there).
  PointsView view;
  view.bytes = f.points();
  view.layout = static_cast<PointLayout>(static_cast<int>(f.point_encoding()));
  view.compression = static_cast<PointCompression>(static_cast<int>(f.points_compression()));
  view.point_step_m = f.point_step_m();
  view.intensity_step = f.intensity_step();
  return mapserver::DecodePoints(view, n, "frame.");
}

// ScanFrame.probabilities and probabilities_source (common/packed_probabilities.h).
Status DecodeRobotProbabilities(const v1::ScanFrame& f, IngestFrame* out) {
  const std::string& source = f.probabilities_source();
  if (f.probabilities().empty()) {
    if (!source.empty()) return Bad("probabilities_source", "given without probabilities");
    return Status::Ok();
  }
  if (source.empty() || source.size() > kMaxProbabilitiesSourceChars) {
    return Bad("probabilities_source", "required with probabilities: 1 to " +
                                           std::to_string(kMaxProbabilitiesSourceChars) + " characters");
  }
  for (const char c : source) {
    if (c < 0x20 || c > 0x7e) return Bad("probabilities_source", "printable ASCII characters only");
  }
  StatusOr<DynamicProbabilitiesPerPoint> unpacked =
      UnpackProbabilities(f.probabilities(), out->points_sensor.size(), "frame.probabilities");
  if (!unpacked.ok()) return unpacked.status();
  out->probabilities = std::move(*unpacked);
  out->probabilities_source = source;
  return Status::Ok();
}

}  // namespace

StatusOr<IngestFrame> DecodeScanFrame(const v1::ScanFrame& f, const FrameLimits& limits) {
  IngestFrame out;
  if (f.seq() == 0) return Bad("seq", "must be >= 1");
  out.seq = f.seq();
  if (!std::isfinite(f.timestamp_s())) return Bad("timestamp_s", "must be finite");
  out.timestamp_s = f.timestamp_s();
  StatusOr<std::vector<PointXYZI>> points = DecodePoints(f, limits);
  if (!points.ok()) return points.status();
  out.points_sensor = std::move(*points);
  out.rings.resize(f.rings().size() / 2);
  for (size_t i = 0; i < out.rings.size(); ++i) {
    out.rings[i] = static_cast<uint16_t>(static_cast<uint8_t>(f.rings()[2 * i]) |
                                         (static_cast<uint16_t>(static_cast<uint8_t>(f.rings()[2 * i + 1])) << 8));
  }
  if (!f.has_t_odom_base()) return Bad("t_odom_base", "required");
  StatusOr<Transform3d> odom = proto::TransformFromProto(f.t_odom_base(), "frame.t_odom_base");
  if (!odom.ok()) return odom.status();
  out.T_odom_base = *odom;
  if (!f.has_t_base_sensor()) return Bad("t_base_sensor", "required");
  StatusOr<Transform3d> calib = proto::TransformFromProto(f.t_base_sensor(), "frame.t_base_sensor");
  if (!calib.ok()) return calib.status();
  out.T_base_sensor = *calib;
  if (f.has_t_map_sensor()) {
    StatusOr<Transform3d> pose = proto::TransformFromProto(f.t_map_sensor(), "frame.t_map_sensor");
    if (!pose.ok()) return pose.status();
    out.T_map_sensor = *pose;
  }
  if (f.has_gnss()) {
    const v1::GnssFix& g = f.gnss();
    if (!(std::abs(g.lat_deg()) <= 90.0)) return Bad("gnss.lat_deg", "expected -90..90");
    if (!(std::abs(g.lon_deg()) <= 180.0)) return Bad("gnss.lon_deg", "expected -180..180");
    if (!std::isfinite(g.alt_m())) return Bad("gnss.alt_m", "must be finite");
    if (!(g.horizontal_stddev_m() > 0.0) || !std::isfinite(g.horizontal_stddev_m())) {
      return Bad("gnss.horizontal_stddev_m", "must be finite and > 0");
    }
    out.gnss = GnssFix{g.lat_deg(), g.lon_deg(), g.alt_m(), g.horizontal_stddev_m()};
  }
  out.sensor_id = f.sensor_id();
  MAPSERVER_RETURN_IF_ERROR(DecodeRobotProbabilities(f, &out));
  return out;
}

}  // namespace mapserver::pipeline
