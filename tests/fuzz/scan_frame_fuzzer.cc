// Fuzz target: the bytes of one ingest message as the gRPC layer hands them over
// (mapserver.v1.ScanFrame wire format) -> ParseFromArray -> pipeline::DecodeScanFrame.
//
// Properties beyond "no crash": a rejected frame gets INVALID_ARGUMENT naming a `frame.` field;
// an accepted one holds exactly point_count finite points (equal to the wire bytes for
// uncompressed float32 frames), and poses whose rotations are orthonormal.
#include <cmath>
#include <limits>

#include "server/pipeline/ingest_frame.h"
#include "tests/fuzz/fuzz_check.h"

namespace mapserver::fuzz {
namespace {

bool IsRigid(const Transform3d& T) {
  if (!T.matrix().allFinite()) return false;
  const Eigen::Matrix3d R = T.linear();
  return (R.transpose() * R - Eigen::Matrix3d::Identity()).cwiseAbs().maxCoeff() < 1e-9 &&
         std::abs(R.determinant() - 1.0) < 1e-9;
}

void CheckAccepted(const v1::ScanFrame& wire, const pipeline::IngestFrame& frame) {
  Require(frame.seq == wire.seq() && frame.seq >= 1, "seq copied and >= 1");
  Require(std::isfinite(frame.timestamp_s), "finite timestamp");
  Require(frame.points_sensor.size() == wire.point_count(), "point_count points");
  if (wire.point_encoding() == v1::POINT_ENCODING_FLOAT32 && wire.points_compression() == v1::POINT_COMPRESSION_NONE) {
    Require(wire.points().size() == frame.points_sensor.size() * sizeof(PointXYZI), "16 bytes a point");
    Require(SameBytes(wire.points().data(), frame.points_sensor.data(), wire.points().size()),
            "points equal the wire bytes");
  } else if (wire.points_compression() == v1::POINT_COMPRESSION_NONE) {
    Require(wire.points().size() == frame.points_sensor.size() * 8, "8 bytes a point (int16 encodings)");
  }
  for (const PointXYZI& p : frame.points_sensor) {
    Require(std::isfinite(p.x) && std::isfinite(p.y) && std::isfinite(p.z) && std::isfinite(p.intensity),
            "finite points");
  }
  Require(IsRigid(frame.T_odom_base) && IsRigid(frame.T_base_sensor), "rigid odometry and calibration");
  Require(frame.T_map_sensor.has_value() == wire.has_t_map_sensor(), "t_map_sensor kept when sent");
  if (frame.T_map_sensor) Require(IsRigid(*frame.T_map_sensor), "rigid t_map_sensor");
  Require(frame.gnss.has_value() == wire.has_gnss(), "gnss kept when sent");
  if (frame.gnss) Require(frame.gnss->horizontal_stddev_m > 0.0, "positive GNSS stddev");
}

}  // namespace
}  // namespace mapserver::fuzz

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace mapserver;
  if (size > static_cast<size_t>(std::numeric_limits<int>::max())) return 0;
  v1::ScanFrame wire;
  if (!wire.ParseFromArray(data, static_cast<int>(size))) return 0;  // gRPC drops these itself
  const pipeline::FrameLimits limits;  // the server's default limit
  StatusOr<pipeline::IngestFrame> frame = pipeline::DecodeScanFrame(wire, limits);
  if (!frame.ok()) {
    fuzz::RequireDocumentedError(frame.status(), {StatusCode::kInvalidArgument}, "DecodeScanFrame");
    fuzz::Require(frame.status().message().starts_with("frame."), "the error names a frame field");
    return 0;
  }
  fuzz::CheckAccepted(wire, *frame);
  return 0;
}
