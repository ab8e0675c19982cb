#include "common/point_codec.h"

#include <gtest/gtest.h>
#include <zstd.h>

#include <cmath>
#include <cstring>
#include <limits>
#include <random>
#include <string>
#include <vector>

namespace mapserver {
namespace {

// A scan-like cloud: rings of points around the sensor, ranges 2..70 m, intensities 0..0.99.
std::vector<PointXYZI> Cloud(size_t n, uint32_t seed = 7) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> range(2.f, 70.f), noise(-0.05f, 0.05f), intensity(0.f, 0.99f);
  std::vector<PointXYZI> points(n);
  for (size_t i = 0; i < n; ++i) {
    const float azimuth = static_cast<float>(i) * 0.003f;
    const float r = range(rng);
    points[i] = {r * std::cos(azimuth), r * std::sin(azimuth), -1.7f + noise(rng), intensity(rng)};
  }
  return points;
}

PointsView ViewOf(const EncodedPoints& e) {
  return PointsView{e.bytes, e.layout, e.compression, e.point_step_m, e.intensity_step};
}

PointEncoding Named(std::string_view name) {
  StatusOr<PointEncoding> e = PointEncodingOfName(name);
  EXPECT_TRUE(e.ok()) << name;
  return e.ok() ? *e : PointEncoding{};
}

void ExpectRejected(const StatusOr<std::vector<PointXYZI>>& r, const std::string& prefix) {
  ASSERT_FALSE(r.ok());
  EXPECT_EQ(r.status().code(), StatusCode::kInvalidArgument);
  EXPECT_EQ(r.status().message().rfind(prefix, 0), 0u) << r.status().message();
}

TEST(PointCodecTest, Float32EncodingsRoundTripExactly) {
  const std::vector<PointXYZI> in = Cloud(1000);
  for (const char* name : {"float32", "float32-zstd"}) {
    StatusOr<EncodedPoints> e = EncodePoints(in, Named(name));
    ASSERT_TRUE(e.ok()) << e.status().ToString();
    EXPECT_EQ(e->point_step_m, 0.f);
    EXPECT_EQ(e->intensity_step, 0.f);
    if (e->compression == PointCompression::kNone) {
      ASSERT_EQ(e->bytes.size(), in.size() * 16);  // today's wire layout, byte for byte
      EXPECT_EQ(std::memcmp(e->bytes.data(), in.data(), e->bytes.size()), 0);
    }
    StatusOr<std::vector<PointXYZI>> out = DecodePoints(ViewOf(*e), in.size());
    ASSERT_TRUE(out.ok()) << name << ": " << out.status().ToString();
    ASSERT_EQ(out->size(), in.size());
    EXPECT_EQ(std::memcmp(out->data(), in.data(), in.size() * sizeof(PointXYZI)), 0) << name;
  }
}

TEST(PointCodecTest, Int16EncodingsRoundTripWithinHalfAStep) {
  const std::vector<PointXYZI> in = Cloud(5000);
  for (const char* name : {"int16", "int16-zstd", "int16-delta-zstd"}) {
    StatusOr<EncodedPoints> e = EncodePoints(in, Named(name));
    ASSERT_TRUE(e.ok()) << e.status().ToString();
    EXPECT_FLOAT_EQ(e->point_step_m, 0.004f);  // 70 m fits in 32767 steps of 4 mm
    EXPECT_GT(e->intensity_step, 0.f);
    if (e->compression == PointCompression::kNone) {
      EXPECT_EQ(e->bytes.size(), in.size() * 8);
    }
    StatusOr<std::vector<PointXYZI>> out = DecodePoints(ViewOf(*e), in.size());
    ASSERT_TRUE(out.ok()) << name << ": " << out.status().ToString();
    const float bound = 0.5f * e->point_step_m + 1e-5f;
    const float intensity_bound = 0.5f * e->intensity_step + 1e-6f;
    for (size_t i = 0; i < in.size(); ++i) {
      ASSERT_NEAR((*out)[i].x, in[i].x, bound) << name << " " << i;
      ASSERT_NEAR((*out)[i].y, in[i].y, bound) << name << " " << i;
      ASSERT_NEAR((*out)[i].z, in[i].z, bound) << name << " " << i;
      ASSERT_NEAR((*out)[i].intensity, in[i].intensity, intensity_bound) << name << " " << i;
    }
  }
}

TEST(PointCodecTest, DeltaCodingMatchesPlainInt16) {
  const std::vector<PointXYZI> in = Cloud(3000);
  PointEncoding plain = Named("int16"), delta = Named("int16-delta-zstd");
  delta.compression = PointCompression::kNone;
  StatusOr<EncodedPoints> a = EncodePoints(in, plain), b = EncodePoints(in, delta);
  ASSERT_TRUE(a.ok() && b.ok());
  EXPECT_NE(a->bytes, b->bytes);
  StatusOr<std::vector<PointXYZI>> pa = DecodePoints(ViewOf(*a), in.size()), pb = DecodePoints(ViewOf(*b), in.size());
  ASSERT_TRUE(pa.ok() && pb.ok());
  EXPECT_EQ(std::memcmp(pa->data(), pb->data(), in.size() * sizeof(PointXYZI)), 0);
}

TEST(PointCodecTest, FarPointsGetTheCoarserStepThatHoldsThem) {
  std::vector<PointXYZI> in = Cloud(100);
  in[10].x = -200.f;  // beyond the 131 m of 4 mm steps
  StatusOr<EncodedPoints> e = EncodePoints(in, Named("int16-delta-zstd"));
  ASSERT_TRUE(e.ok()) << e.status().ToString();
  EXPECT_GT(e->point_step_m, 200.f / 32767.f);
  EXPECT_LT(e->point_step_m, 200.f / 32767.f * 1.001f);
  StatusOr<std::vector<PointXYZI>> out = DecodePoints(ViewOf(*e), in.size());
  ASSERT_TRUE(out.ok());
  EXPECT_NEAR((*out)[10].x, -200.f, 0.5f * e->point_step_m + 1e-4f);
}

TEST(PointCodecTest, AllZeroIntensitiesStayZero) {
  std::vector<PointXYZI> in = Cloud(10);
  for (PointXYZI& p : in) p.intensity = 0.f;
  StatusOr<EncodedPoints> e = EncodePoints(in, Named("int16"));
  ASSERT_TRUE(e.ok());
  EXPECT_EQ(e->intensity_step, 1.f);
  StatusOr<std::vector<PointXYZI>> out = DecodePoints(ViewOf(*e), in.size());
  ASSERT_TRUE(out.ok());
  for (const PointXYZI& p : *out) EXPECT_EQ(p.intensity, 0.f);
}

TEST(PointCodecTest, EncodeRefusesWhatTheRecordsCannotHold) {
  std::vector<PointXYZI> in = Cloud(10);
  in[3].y = std::numeric_limits<float>::quiet_NaN();
  StatusOr<EncodedPoints> nan = EncodePoints(in, Named("int16"));
  ASSERT_FALSE(nan.ok());
  EXPECT_EQ(nan.status().message().rfind("points[3]:", 0), 0u) << nan.status().message();

  in = Cloud(10);
  in[4].intensity = -1.f;
  EXPECT_EQ(EncodePoints(in, Named("int16")).status().code(), StatusCode::kInvalidArgument);
  EXPECT_TRUE(EncodePoints(in, Named("float32")).ok());  // float32 holds any finite value

  in = Cloud(10);
  in[5].z = 40000.f;  // beyond 32767 steps of the coarsest step (1 m)
  EXPECT_EQ(EncodePoints(in, Named("int16")).status().code(), StatusCode::kInvalidArgument);

  PointEncoding bad_step = Named("int16");
  bad_step.point_step_m = 0.f;
  EXPECT_EQ(EncodePoints({}, bad_step).status().code(), StatusCode::kInvalidArgument);
  PointEncoding bad_level = Named("int16-zstd");
  bad_level.zstd_level = 0;
  EXPECT_EQ(EncodePoints({}, bad_level).status().code(), StatusCode::kInvalidArgument);
}

TEST(PointCodecTest, NamesRoundTripAndUnknownNamesAreRefused) {
  for (const std::string& name : PointEncodingNames()) EXPECT_TRUE(PointEncodingOfName(name).ok()) << name;
  EXPECT_TRUE(PointEncodingOfName(kDefaultPointEncodingName).ok());
  const PointEncoding defaults;
  const PointEncoding by_name = Named(kDefaultPointEncodingName);
  EXPECT_EQ(defaults.layout, by_name.layout);
  EXPECT_EQ(defaults.compression, by_name.compression);
  EXPECT_EQ(PointEncodingOfName("int8").status().code(), StatusCode::kInvalidArgument);
}

TEST(PointCodecTest, DecodeRefusesUnknownLayoutAndCompression) {
  const std::string bytes(16, '\0');
  PointsView v{bytes, static_cast<PointLayout>(7), PointCompression::kNone, 0.f, 0.f};
  ExpectRejected(DecodePoints(v, 1, "frame."), "frame.point_encoding: unknown value 7");
  v.layout = PointLayout::kFloat32;
  v.compression = static_cast<PointCompression>(-1);
  ExpectRejected(DecodePoints(v, 1, "frame."), "frame.points_compression: unknown value -1");
}

TEST(PointCodecTest, DecodeRefusesStepsOutOfRangeOrMisplaced) {
  const std::string bytes(8, '\0');
  for (float step : {0.f, -0.004f, 5e-5f, 1.5f, std::numeric_limits<float>::quiet_NaN(),
                     std::numeric_limits<float>::infinity()}) {
    const PointsView v{bytes, PointLayout::kInt16, PointCompression::kNone, step, 1.f};
    ExpectRejected(DecodePoints(v, 1, "frame."), "frame.point_step_m:");
  }
  for (float step : {0.f, -1.f, 2e6f, std::numeric_limits<float>::quiet_NaN()}) {
    const PointsView v{bytes, PointLayout::kInt16Delta, PointCompression::kNone, 0.004f, step};
    ExpectRejected(DecodePoints(v, 1, "frame."), "frame.intensity_step:");
  }
  const std::string floats(16, '\0');
  ExpectRejected(DecodePoints({floats, PointLayout::kFloat32, PointCompression::kNone, 0.004f, 0.f}, 1, "frame."),
                 "frame.point_step_m: must be unset");
  ExpectRejected(DecodePoints({floats, PointLayout::kFloat32, PointCompression::kNone, 0.f, 1.f}, 1, "frame."),
                 "frame.intensity_step: must be unset");
}

TEST(PointCodecTest, DecodeRefusesWrongSizes) {
  ExpectRejected(DecodePoints({std::string(31, '\0'), PointLayout::kFloat32, PointCompression::kNone, 0.f, 0.f}, 2,
                              "frame."),
                 "frame.points: expected 32 bytes (16 per point for point_count 2), got 31");
  ExpectRejected(DecodePoints({std::string(17, '\0'), PointLayout::kInt16, PointCompression::kNone, 0.004f, 1.f}, 2,
                              "frame."),
                 "frame.points: expected 16 bytes (8 per point for point_count 2), got 17");
}

TEST(PointCodecTest, DecodeRefusesNonFiniteFloats) {
  for (const char* name : {"float32", "float32-zstd"}) {
    std::vector<PointXYZI> in = Cloud(5);
    in[2].intensity = std::numeric_limits<float>::infinity();
    StatusOr<EncodedPoints> e = EncodePoints(in, Named(name));  // float32 copies what it gets
    ASSERT_TRUE(e.ok());
    ExpectRejected(DecodePoints(ViewOf(*e), in.size(), "frame."), "frame.points[2]: non-finite");
  }
}

// One zstd frame of `raw`; without `with_size` the header does not state the content size (as
// a streamed frame), so only decompressing tells it.
std::string Zstd(const std::string& raw, bool with_size = true) {
  ZSTD_CCtx* cctx = ZSTD_createCCtx();
  static_cast<void>(ZSTD_CCtx_setParameter(cctx, ZSTD_c_contentSizeFlag, with_size ? 1 : 0));
  std::string out(ZSTD_compressBound(raw.size()), '\0');
  const size_t n = ZSTD_compress2(cctx, out.data(), out.size(), raw.data(), raw.size());
  ZSTD_freeCCtx(cctx);
  EXPECT_FALSE(ZSTD_isError(n));
  out.resize(ZSTD_isError(n) ? 0 : n);
  return out;
}

TEST(PointCodecTest, DecodeRefusesZstdThatIsNotExactlyPointCountRecords) {
  const auto view = [](const std::string& bytes) {
    return PointsView{bytes, PointLayout::kInt16, PointCompression::kZstd, 0.004f, 1.f};
  };
  // Not zstd at all.
  ExpectRejected(DecodePoints(view(std::string(40, 'x')), 5, "frame."), "frame.points: not a zstd frame");
  ExpectRejected(DecodePoints(view(""), 5, "frame."), "frame.points:");
  // A frame stating the wrong size is refused before decompressing.
  ExpectRejected(DecodePoints(view(Zstd(std::string(39, '\0'))), 5, "frame."),
                 "frame.points: zstd frame holds 39 bytes, expected 40 (8 per point for point_count 5)");
  // A decompression bomb: 16 MiB of zeros in a few kB, claimed for 5 points.
  ExpectRejected(DecodePoints(view(Zstd(std::string(16 << 20, '\0'), false)), 5, "frame."),
                 "frame.points: zstd data decompresses to more than 40 bytes");
  ExpectRejected(DecodePoints(view(Zstd(std::string(16 << 20, '\0'))), 5, "frame."),
                 "frame.points: zstd frame holds 16777216 bytes");
  // Too short without a stated size.
  ExpectRejected(DecodePoints(view(Zstd(std::string(39, '\0'), false)), 5, "frame."),
                 "frame.points: zstd data decompresses to 39 bytes, expected 40");
  // Corrupted in the middle, and cut short.
  std::string good = Zstd(std::string(4000, 'a') + std::string(4000, 'b'));
  ASSERT_TRUE(DecodePoints(view(good), 1000, "frame.").ok());
  std::string cut = good.substr(0, good.size() - 3);
  ExpectRejected(DecodePoints(view(cut), 1000, "frame."), "frame.points: zstd data does not decompress");
  std::string trailing = good + "junk";
  ExpectRejected(DecodePoints(view(trailing), 1000, "frame."), "frame.points:");
}

}  // namespace
}  // namespace mapserver
