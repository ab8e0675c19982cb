// One ScanFrame of the ingest stream, decoded and validated (DESIGN §7: bad input gets a precise
// INVALID_ARGUMENT naming the field and never reaches the pipeline).
// Thread-safety: pure functions on values.
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <vector>

#include "mapserver/v1/ingest.pb.h"
#include "common/dynamic_probabilities.h"
#include "common/pose.h"
#include "common/scan.h"
#include "common/status.h"

namespace mapserver::pipeline {

struct GnssFix {
  double lat_deg = 0.0;
  double lon_deg = 0.0;
  double alt_m = 0.0;
  double horizontal_stddev_m = 0.0;
};

struct IngestFrame {
  uint64_t seq = 0;
  double timestamp_s = 0.0;
  std::vector<PointXYZI> points_sensor;
  Transform3d T_odom_base = Transform3d::Identity();
  Transform3d T_base_sensor = Transform3d::Identity();
  std::optional<Transform3d> T_map_sensor;  // provided by the robot
  std::optional<GnssFix> gnss;
  std::string sensor_id;
  // ScanFrame.rings: the laser ring of each point, or empty.
  std::vector<uint16_t> rings;
  // Estimated on the robot (ScanFrame.probabilities), one per point; empty: the server estimates.
  DynamicProbabilitiesPerPoint probabilities;
  std::string probabilities_source;  // what produced `probabilities`; "" when empty
};

inline constexpr size_t kMaxProbabilitiesSourceChars = 64;

struct FrameLimits {
  uint32_t max_points_per_frame = 500000;
};

// Decodes `frame`. INVALID_ARGUMENT naming the field for: seq 0; a non-finite timestamp;
// point_count 0 or above the limit; rings present but not 2 bytes per point; `points` and its
// encoding fields as DecodePoints (common/point_codec.h) checks them: an unknown
// point_encoding or points_compression, point_step_m / intensity_step out of range (or given
// with float32), `points` not exactly point_count records, zstd data that does not decompress
// to exactly point_count records (never more is decompressed), a non-finite coordinate or
// intensity (names the point index);
// missing or invalid t_odom_base / t_base_sensor; an invalid t_map_sensor; a GNSS fix out of
// range or with a non-positive stddev; probabilities not 2 bytes per point or a point's pair
// above 255 (names the point index); probabilities_source missing, too long or not printable
// ASCII with probabilities, or given without them.
StatusOr<IngestFrame> DecodeScanFrame(const v1::ScanFrame& frame, const FrameLimits& limits);

}  // namespace mapserver::pipeline
