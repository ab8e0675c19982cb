#include "server/pipeline/ingest_frame.h"

#include "common/packed_probabilities.h"
#include "common/point_codec.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <limits>

#include "proto/convert.h"

namespace mapserver::pipeline {
namespace {

v1::ScanFrame ValidFrame(size_t n) {
  v1::ScanFrame f;
  f.set_seq(7);
  f.set_timestamp_s(12.5);
  f.set_point_count(static_cast<uint32_t>(n));
  std::string bytes(n * 16, '\0');
  for (size_t i = 0; i < n; ++i) {
    const float v[4] = {static_cast<float>(i), 2.f, -1.f, 0.5f};
    std::memcpy(bytes.data() + i * 16, v, 16);
  }
  f.set_points(bytes);
  Transform3d odom = Transform3d::Identity();
  odom.translation() = Eigen::Vector3d(1, 2, 3);
  *f.mutable_t_odom_base() = proto::TransformToProto(odom);
  *f.mutable_t_base_sensor() = proto::TransformToProto(Transform3d::Identity());
  return f;
}

std::string ErrorOf(const v1::ScanFrame& f, uint32_t max_points = 1000) {
  StatusOr<IngestFrame> d = DecodeScanFrame(f, FrameLimits{max_points});
  if (d.ok()) return "";
  EXPECT_EQ(d.status().code(), StatusCode::kInvalidArgument);
  return d.status().message();
}

TEST(IngestFrameTest, DecodesPointsAndTransforms) {
  v1::ScanFrame f = ValidFrame(3);
  Transform3d pose = Transform3d::Identity();
  pose.linear() = Eigen::AngleAxisd(0.3, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  *f.mutable_t_map_sensor() = proto::TransformToProto(pose);
  StatusOr<IngestFrame> d = DecodeScanFrame(f, FrameLimits{});
  ASSERT_TRUE(d.ok()) << d.status().message();
  EXPECT_EQ(d->seq, 7u);
  ASSERT_EQ(d->points_sensor.size(), 3u);
  EXPECT_EQ(d->points_sensor[2].x, 2.f);
  EXPECT_EQ(d->points_sensor[1].intensity, 0.5f);
  EXPECT_TRUE(d->T_odom_base.translation().isApprox(Eigen::Vector3d(1, 2, 3)));
  ASSERT_TRUE(d->T_map_sensor.has_value());
  EXPECT_TRUE(d->T_map_sensor->linear().isApprox(pose.linear(), 1e-12));
}

TEST(IngestFrameTest, DecodesRingsAsLittleEndianUint16PerPoint) {
  v1::ScanFrame f = ValidFrame(3);
  EXPECT_TRUE(DecodeScanFrame(f, FrameLimits{})->rings.empty());
  f.set_rings(std::string("\x00\x00\x05\x00\x01\x02", 6));
  StatusOr<IngestFrame> d = DecodeScanFrame(f, FrameLimits{});
  ASSERT_TRUE(d.ok()) << d.status().message();
  EXPECT_EQ(d->rings, (std::vector<uint16_t>{0, 5, 0x0201}));
}

// Probabilities estimated on the robot (common/packed_probabilities.h).
TEST(IngestFrameTest, DecodesRobotProbabilitiesAndRefusesBadOnes) {
  v1::ScanFrame f = ValidFrame(3);
  f.set_probabilities(PackProbabilities({DynamicProbabilities::Certain(DynamicType::kMoving),
                                         DynamicProbabilities::Certain(DynamicType::kStatic),
                                         DynamicProbabilities::Normalized(0.2f, 0.8f, 0.f)}));
  f.set_probabilities_source("cnn on the robot");
  StatusOr<IngestFrame> d = DecodeScanFrame(f, FrameLimits{});
  ASSERT_TRUE(d.ok()) << d.status().message();
  ASSERT_EQ(d->probabilities.size(), 3u);
  EXPECT_EQ(d->probabilities[0].p_moving, 1.f);
  EXPECT_EQ(d->probabilities[1].p_static, 1.f);
  EXPECT_NEAR(d->probabilities[2].p_movable, 0.8f, 0.5f / 255.f);
  EXPECT_EQ(d->probabilities_source, "cnn on the robot");

  EXPECT_TRUE(DecodeScanFrame(ValidFrame(3), FrameLimits{})->probabilities.empty());  // the server estimates

  v1::ScanFrame no_source = f;
  no_source.clear_probabilities_source();
  EXPECT_NE(ErrorOf(no_source).find("frame.probabilities_source: required with probabilities"), std::string::npos);
  v1::ScanFrame long_source = f;
  long_source.set_probabilities_source(std::string(65, 'x'));
  EXPECT_NE(ErrorOf(long_source).find("frame.probabilities_source"), std::string::npos);
  v1::ScanFrame control = f;
  control.set_probabilities_source("cnn\n");
  EXPECT_NE(ErrorOf(control).find("frame.probabilities_source: printable ASCII"), std::string::npos);
  v1::ScanFrame source_only = ValidFrame(3);
  source_only.set_probabilities_source("cnn");
  EXPECT_NE(ErrorOf(source_only).find("frame.probabilities_source: given without probabilities"), std::string::npos);
  v1::ScanFrame short_bytes = f;
  short_bytes.set_probabilities(std::string(4, '\0'));
  EXPECT_NE(ErrorOf(short_bytes).find("frame.probabilities: expected 2 bytes per point (6), got 4"), std::string::npos);
  v1::ScanFrame over = f;
  std::string bytes = f.probabilities();
  bytes[4] = static_cast<char>(255);
  bytes[5] = static_cast<char>(1);
  over.set_probabilities(bytes);
  EXPECT_NE(ErrorOf(over).find("frame.probabilities[2]"), std::string::npos) << ErrorOf(over);
}

TEST(IngestFrameTest, BadFieldsAreNamed) {
  v1::ScanFrame f = ValidFrame(3);
  f.set_seq(0);
  EXPECT_NE(ErrorOf(f).find("frame.seq"), std::string::npos);
  f = ValidFrame(3);
  f.set_point_count(4);
  EXPECT_NE(ErrorOf(f).find("frame.points: expected 64 bytes"), std::string::npos);
  f = ValidFrame(3);
  EXPECT_NE(ErrorOf(f, 2).find("frame.point_count: 3 exceeds the limit of 2"), std::string::npos);
  f = ValidFrame(3);
  std::string bytes = f.points();
  const float nan = std::numeric_limits<float>::quiet_NaN();
  std::memcpy(bytes.data() + 16 + 4, &nan, 4);
  f.set_points(bytes);
  EXPECT_NE(ErrorOf(f).find("frame.points[1]: non-finite"), std::string::npos);
  f = ValidFrame(3);
  f.clear_t_odom_base();
  EXPECT_NE(ErrorOf(f).find("frame.t_odom_base: required"), std::string::npos);
  f = ValidFrame(3);
  f.mutable_t_base_sensor()->mutable_rotation()->set_w(0.0);  // all-zero quaternion
  EXPECT_NE(ErrorOf(f).find("frame.t_base_sensor.rotation: expected a unit quaternion"), std::string::npos);
  f = ValidFrame(3);
  f.set_rings("abc");
  EXPECT_NE(ErrorOf(f).find("frame.rings"), std::string::npos);
  f = ValidFrame(3);
  f.mutable_gnss()->set_lat_deg(91);
  f.mutable_gnss()->set_horizontal_stddev_m(1);
  EXPECT_NE(ErrorOf(f).find("frame.gnss.lat_deg"), std::string::npos);
  f = ValidFrame(3);
  f.set_timestamp_s(std::numeric_limits<double>::infinity());
  EXPECT_NE(ErrorOf(f).find("frame.timestamp_s"), std::string::npos);
  f = ValidFrame(3);
  f.set_point_count(0);
  f.set_points("");
  EXPECT_NE(ErrorOf(f).find("frame.point_count: must be > 0"), std::string::npos);
}

// The compact encodings (common/point_codec.h) decode to what the client encoded; an unset
// encoding is float32 (ValidFrame above is such a frame of an older robot).
TEST(IngestFrameTest, DecodesCompactPointEncodings) {
  std::vector<PointXYZI> in;
  for (int i = 0; i < 500; ++i) {
    in.push_back({20.f + 0.01f * static_cast<float>(i), -3.f, 0.5f, 0.01f * static_cast<float>(i % 100)});
  }
  for (const std::string& name : PointEncodingNames()) {
    StatusOr<EncodedPoints> e = EncodePoints(in, *PointEncodingOfName(name));
    ASSERT_TRUE(e.ok()) << name;
    v1::ScanFrame f = ValidFrame(in.size());
    f.set_point_encoding(static_cast<v1::PointEncoding>(static_cast<int>(e->layout)));
    f.set_points_compression(static_cast<v1::PointCompression>(static_cast<int>(e->compression)));
    f.set_point_step_m(e->point_step_m);
    f.set_intensity_step(e->intensity_step);
    f.set_points(e->bytes);
    StatusOr<IngestFrame> d = DecodeScanFrame(f, FrameLimits{});
    ASSERT_TRUE(d.ok()) << name << ": " << d.status().message();
    ASSERT_EQ(d->points_sensor.size(), in.size());
    const float bound = e->layout == PointLayout::kFloat32 ? 0.f : 0.5f * e->point_step_m + 1e-5f;
    for (size_t i = 0; i < in.size(); ++i) {
      ASSERT_NEAR(d->points_sensor[i].x, in[i].x, bound) << name << " " << i;
      ASSERT_NEAR(d->points_sensor[i].z, in[i].z, bound) << name << " " << i;
    }
  }
}

TEST(IngestFrameTest, BadPointEncodingFieldsAreNamed) {
  v1::ScanFrame f = ValidFrame(3);
  f.set_point_encoding(static_cast<v1::PointEncoding>(9));
  EXPECT_NE(ErrorOf(f).find("frame.point_encoding: unknown value 9"), std::string::npos) << ErrorOf(f);
  f = ValidFrame(3);
  f.set_points_compression(static_cast<v1::PointCompression>(2));
  EXPECT_NE(ErrorOf(f).find("frame.points_compression: unknown value 2"), std::string::npos) << ErrorOf(f);
  f = ValidFrame(3);
  f.set_point_encoding(v1::POINT_ENCODING_INT16);  // 48 bytes are not 3 records of 8
  f.set_point_step_m(0.004f);
  f.set_intensity_step(1.f);
  EXPECT_NE(ErrorOf(f).find("frame.points: expected 24 bytes (8 per point"), std::string::npos) << ErrorOf(f);
  f.set_point_step_m(0.f);
  EXPECT_NE(ErrorOf(f).find("frame.point_step_m"), std::string::npos) << ErrorOf(f);
  f = ValidFrame(3);
  f.set_points_compression(v1::POINT_COMPRESSION_ZSTD);
  EXPECT_NE(ErrorOf(f).find("frame.points: not a zstd frame"), std::string::npos) << ErrorOf(f);
  // The limit on point_count comes first: nothing is decompressed for a frame above it.
  f.set_point_count(5000);
  EXPECT_NE(ErrorOf(f).find("frame.point_count: 5000 exceeds"), std::string::npos) << ErrorOf(f);
}

}  // namespace
}  // namespace mapserver::pipeline
