// PCD reader and writers, on the kitti-tracking scans and hand-made files.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <cstring>

#include "readers/file_util.h"
#include "readers/kitti_tracking.h"
#include "readers/lzf.h"
#include "readers/pcd.h"
#include "readers/xz.h"
#include "tests/readers/readers_test_util.h"
#include "tests/testdata/testdata.h"

namespace mapserver::readers {
namespace {

using testdata::DataPath;

Scan SmallScan(bool with_ring) {
  Scan scan;
  scan.points_sensor = {{1.5f, -2.25f, 0.125f, 0.5f},
                        {-70.123456f, 33.000001f, -1.75f, 0.99f},
                        {0.f, 0.f, 0.f, 0.f},
                        {1e-7f, -1e-7f, 3.4e38f, 0.01f}};
  if (with_ring) scan.ring = {0, 63, 7, 65535};
  return scan;
}

void ExpectSameScan(const Scan& a, const Scan& b) {
  ASSERT_EQ(a.size(), b.size());
  for (size_t i = 0; i < a.size(); ++i) {
    EXPECT_EQ(a.points_sensor[i].x, b.points_sensor[i].x) << i;
    EXPECT_EQ(a.points_sensor[i].y, b.points_sensor[i].y) << i;
    EXPECT_EQ(a.points_sensor[i].z, b.points_sensor[i].z) << i;
    EXPECT_EQ(a.points_sensor[i].intensity, b.points_sensor[i].intensity) << i;
  }
  EXPECT_EQ(a.ring, b.ring);
}

TEST(PcdTest, KittiTrackingFrameAfterUnpacking) {
  testdata::TempDir tmp;
  StatusOr<std::string> path =
      testdata::UnpackXzToDir(DataPath("kitti-tracking-0000/pcd/0000000054.pcd.xz"), tmp.path());
  ASSERT_TRUE(path.ok()) << path.status().ToString();
  StatusOr<std::string> bytes = testdata::ReadFile(*path);
  ASSERT_TRUE(bytes.ok());
  StatusOr<PcdHeader> header = ParsePcdHeader(*bytes, *path);
  ASSERT_TRUE(header.ok()) << header.status().ToString();
  EXPECT_EQ(header->version, "0.7");
  ASSERT_EQ(header->fields.size(), 4u);
  EXPECT_EQ(header->fields[3].name, "intensity");
  EXPECT_EQ(header->point_size, 16u);
  EXPECT_EQ(header->data, PcdDataFormat::kBinary);
  // README: header plus zero padding is exactly 4096 bytes; file size = 4096 + 16 N.
  EXPECT_EQ(bytes->size(), 4096 + 16 * header->points);
  EXPECT_GE(header->data_offset, 188u);
  EXPECT_LE(header->data_offset, 190u);

  StatusOr<Scan> raw = ReadPcd(*path);  // generic reader: keeps every point
  ASSERT_TRUE(raw.ok()) << raw.status().ToString();
  ASSERT_EQ(raw->size(), header->points);
  const PointXYZI& last = raw->points_sensor.back();
  EXPECT_EQ(last.x, 0.f);
  EXPECT_EQ(last.intensity, 0.f);

  StatusOr<Scan> scan = ReadKittiTrackingScan(*path);  // dataset helper: drops the quirk
  ASSERT_TRUE(scan.ok()) << scan.status().ToString();
  EXPECT_EQ(scan->size(), header->points - 1);
  EXPECT_GE(scan->size(), 98533u);  // README range over frames 54-153
  EXPECT_LE(scan->size(), 124123u);
  // Values sit on KITTI's 1 mm grid.
  for (size_t i = 0; i < scan->size(); i += 997) {
    const double x_mm = double{scan->points_sensor[i].x} * 1000.0;
    EXPECT_NEAR(x_mm, std::round(x_mm), 1e-2) << i;
  }
  // Reading the .xz in place gives the same points.
  StatusOr<Scan> direct = ReadKittiTrackingScan(DataPath("kitti-tracking-0000/pcd/0000000054.pcd.xz"));
  ASSERT_TRUE(direct.ok()) << direct.status().ToString();
  ExpectSameScan(*scan, *direct);
}

TEST(PcdTest, DropTrailingZeroPointOnlyDropsAnExactZero) {
  Scan scan = SmallScan(true);
  EXPECT_FALSE(DropTrailingZeroPoint(&scan));  // last point is not zero
  EXPECT_EQ(scan.size(), 4u);
  scan.points_sensor.push_back({0.f, 0.f, 0.f, 0.f});
  scan.ring.push_back(5);
  EXPECT_TRUE(DropTrailingZeroPoint(&scan));
  EXPECT_EQ(scan.size(), 4u);
  EXPECT_EQ(scan.ring.size(), 4u);
  scan.points_sensor.push_back({0.f, 0.f, 0.f, 0.1f});
  EXPECT_FALSE(DropTrailingZeroPoint(&scan));
}

TEST(PcdTest, BinaryAsciiAndCompressedRoundTrips) {
  testdata::TempDir tmp;
  for (bool ring : {false, true}) {
    const Scan scan = SmallScan(ring);
    ASSERT_TRUE(WritePcdBinary(tmp.File("b.pcd"), scan).ok());
    ASSERT_TRUE(WritePcdAscii(tmp.File("a.pcd"), scan).ok());
    ASSERT_TRUE(WritePcdBinaryCompressed(tmp.File("c.pcd"), scan).ok());
    for (const char* name : {"b.pcd", "a.pcd", "c.pcd"}) {
      StatusOr<Scan> back = ReadPcd(tmp.File(name));
      ASSERT_TRUE(back.ok()) << name << ": " << back.status().ToString();
      SCOPED_TRACE(name);
      ExpectSameScan(scan, *back);
    }
    // Binary, then ascii of what was read, then binary again: bytes identical.
    StatusOr<Scan> b = ReadPcd(tmp.File("b.pcd"));
    ASSERT_TRUE(b.ok());
    ASSERT_TRUE(WritePcdAscii(tmp.File("a2.pcd"), *b).ok());
    StatusOr<Scan> a = ReadPcd(tmp.File("a2.pcd"));
    ASSERT_TRUE(a.ok());
    EXPECT_EQ(EncodePcd(*a, PcdDataFormat::kBinary), *testdata::ReadFile(tmp.File("b.pcd")));
  }
  // A real scan through binary_compressed and xz.
  StatusOr<Scan> real = ReadKittiTrackingScan(DataPath("kitti-tracking-0000/pcd/0000000100.pcd.xz"));
  ASSERT_TRUE(real.ok());
  ASSERT_TRUE(WritePcdBinaryCompressed(tmp.File("real.pcd"), *real).ok());
  StatusOr<Scan> back = ReadPcd(tmp.File("real.pcd"));
  ASSERT_TRUE(back.ok()) << back.status().ToString();
  ExpectSameScan(*real, *back);
  real->points_sensor.resize(20000);  // enough for xz, and quick to compress
  StatusOr<std::string> xz = CompressXz(EncodePcd(*real, PcdDataFormat::kBinary), 0);
  ASSERT_TRUE(xz.ok());
  ASSERT_TRUE(testdata::WriteFile(tmp.File("real.pcd.xz"), *xz).ok());
  back = ReadPcd(tmp.File("real.pcd.xz"));
  ASSERT_TRUE(back.ok()) << back.status().ToString();
  ExpectSameScan(*real, *back);
}

TEST(PcdTest, HandWrittenAsciiWithOtherFieldsAndTypes) {
  // Fields in an unusual order, doubles, an 'i' intensity of type U1, a skipped rgb and a
  // skipped COUNT-3 normal, comments and blank lines.
  const std::string pcd =
      "# a comment\n"
      "VERSION .7\n"
      "FIELDS rgb z normal x i y ring\n"
      "SIZE 4 8 4 8 1 4 2\n"
      "TYPE U F F F U F U\n"
      "COUNT 1 1 3 1 1 1 1\n"
      "WIDTH 2\n"
      "HEIGHT 1\n"
      "VIEWPOINT 0 0 0 1 0 0 0\n"
      "POINTS 2\n"
      "DATA ascii\n"
      "4278190080 1.25 0 0 1 -3.5 200 7.0 12\n"
      "\n"
      "0 -0.5 1 0 0 2.0 17 -8 0\n";
  StatusOr<Scan> scan = ParsePcd(pcd, "hand.pcd");
  ASSERT_TRUE(scan.ok()) << scan.status().ToString();
  ASSERT_EQ(scan->size(), 2u);
  EXPECT_EQ(scan->points_sensor[0].x, -3.5f);
  EXPECT_EQ(scan->points_sensor[0].y, 7.0f);
  EXPECT_EQ(scan->points_sensor[0].z, 1.25f);
  EXPECT_EQ(scan->points_sensor[0].intensity, 200.f);
  EXPECT_EQ(scan->points_sensor[1].x, 2.0f);
  EXPECT_EQ(scan->points_sensor[1].y, -8.0f);
  EXPECT_EQ(scan->points_sensor[1].intensity, 17.f);
  ASSERT_TRUE(scan->has_ring());
  EXPECT_EQ(scan->ring[0], 12);
  EXPECT_EQ(scan->ring[1], 0);
}

TEST(PcdTest, HandWrittenBinaryWithMixedTypes) {
  // x F8, y F4, z I2 (integer metres), reflectance U2, a skipped I4 field.
  std::string pcd =
      "VERSION 0.7\nFIELDS x y z reflectance t\nSIZE 8 4 2 2 4\nTYPE F F I U I\nCOUNT 1 1 1 1 1\n"
      "WIDTH 2\nHEIGHT 1\nPOINTS 2\nDATA binary\n";
  for (int i = 0; i < 2; ++i) {
    AppendLittleEndian(double{1.5 + i}, &pcd);
    AppendLittleEndian(float{-2.5f}, &pcd);
    AppendLittleEndian(int16_t{static_cast<int16_t>(-3 - i)}, &pcd);
    AppendLittleEndian(uint16_t{static_cast<uint16_t>(40000 + i)}, &pcd);
    AppendLittleEndian(int32_t{-123456}, &pcd);
  }
  pcd += std::string(100, '\0');  // trailing padding is ignored
  StatusOr<Scan> scan = ParsePcd(pcd, "mixed.pcd");
  ASSERT_TRUE(scan.ok()) << scan.status().ToString();
  ASSERT_EQ(scan->size(), 2u);
  EXPECT_EQ(scan->points_sensor[1].x, 2.5f);
  EXPECT_EQ(scan->points_sensor[1].y, -2.5f);
  EXPECT_EQ(scan->points_sensor[1].z, -4.f);
  EXPECT_EQ(scan->points_sensor[1].intensity, 40001.f);
  EXPECT_FALSE(scan->has_ring());
}

TEST(PcdTest, TrailingBytesReadShortDataFailsWithOffset) {
  testdata::TempDir tmp;
  const std::string bytes = EncodePcd(SmallScan(false), PcdDataFormat::kBinary);
  const size_t header_size = bytes.size() - 4 * 16;
  ASSERT_TRUE(testdata::WriteFile(tmp.File("long.pcd"), bytes + std::string(37, 'x')).ok());
  StatusOr<Scan> long_scan = ReadPcd(tmp.File("long.pcd"));
  ASSERT_TRUE(long_scan.ok()) << long_scan.status().ToString();
  EXPECT_EQ(long_scan->size(), 4u);
  // Cut inside point 2: the error names the offset where point 2 starts.
  ASSERT_TRUE(testdata::WriteFile(tmp.File("short.pcd"), bytes.substr(0, bytes.size() - 20)).ok());
  const Status s = ReadPcd(tmp.File("short.pcd")).status();
  EXPECT_TRUE(IsErrorNaming(s, StatusCode::kDataLoss, tmp.File("short.pcd"),
                            "byte offset " + std::to_string(header_size + 2 * 16)));
}

TEST(PcdTest, MalformedHeadersAreInvalidArgumentWithLine) {
  const std::string base = "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nWIDTH 1\nHEIGHT 1\nPOINTS 1\nDATA ascii\n1 2 3\n";
  ASSERT_TRUE(ParsePcd(base, "ok.pcd").ok());
  const auto with = [&](const std::string& from, const std::string& to) {
    std::string s = base;
    s.replace(s.find(from), from.size(), to);
    return ParsePcd(s, "bad.pcd").status();
  };
  EXPECT_TRUE(IsErrorNaming(with("SIZE 4 4 4", "SIZE 4 4 3"), StatusCode::kInvalidArgument, "bad.pcd", "line 3"));
  EXPECT_TRUE(IsErrorNaming(with("TYPE F F F", "TYPE F F X"), StatusCode::kInvalidArgument, "bad.pcd", "line 4"));
  EXPECT_TRUE(with("TYPE F F F", "TYPE F F U").ok());  // z as U4 is legal
  EXPECT_TRUE(IsErrorNaming(with("FIELDS x y z", "FIELDS x y q"), StatusCode::kInvalidArgument, "bad.pcd", "offset"));
  EXPECT_TRUE(IsErrorNaming(with("POINTS 1", "POINTS 2"), StatusCode::kInvalidArgument, "bad.pcd", "line 8"));
  EXPECT_TRUE(IsErrorNaming(with("WIDTH 1\nHEIGHT 1\nPOINTS 1", "WIDTH 2\nHEIGHT 1\nPOINTS 2"),
                            StatusCode::kDataLoss, "bad.pcd", "line 10"));
  EXPECT_TRUE(IsErrorNaming(with("1 2 3", "1 2 x"), StatusCode::kInvalidArgument, "bad.pcd", "line 9"));
  EXPECT_TRUE(IsErrorNaming(with("DATA ascii", "DATA zip"), StatusCode::kInvalidArgument, "bad.pcd", "line 8"));
  EXPECT_TRUE(IsErrorNaming(with("WIDTH 1", "WIDTH 99999999999999999999"), StatusCode::kInvalidArgument, "bad.pcd", "line 5"));
  EXPECT_TRUE(IsErrorNaming(ParsePcd("VERSION 0.7\nFIELDS x", "cut.pcd").status(), StatusCode::kDataLoss, "cut.pcd", "offset"));
  // A huge POINTS with a tiny body is DATA_LOSS, not an allocation.
  std::string huge = base;
  huge.replace(huge.find("WIDTH 1"), 7, "WIDTH 60000000000");
  huge.replace(huge.find("POINTS 1"), 8, "POINTS 60000000000");
  huge.replace(huge.find("DATA ascii"), 10, "DATA binary");
  EXPECT_TRUE(IsErrorNaming(ParsePcd(huge, "huge.pcd").status(), StatusCode::kDataLoss, "huge.pcd", "offset"));
}

// Seen while writing tests/fuzz/pcd_fuzzer (docs/fuzzing.md), not by the fuzzer: WIDTH and
// HEIGHT are each capped at 2^36, but their product wrapped around 2^64, so WIDTH 2^36 with
// HEIGHT 2^28 and POINTS 0 was accepted as an empty cloud. (Unsigned wrap-around is defined, so
// no sanitizer reports it.)
TEST(PcdTest, WidthTimesHeightBeyondTheCapIsInvalidNamingBoth) {
  const std::string pcd = "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nWIDTH 68719476736\n"
                          "HEIGHT 268435456\nPOINTS 0\nDATA ascii\n";
  const Status status = ParsePcd(pcd, "wrap.pcd").status();
  EXPECT_TRUE(IsErrorNaming(status, StatusCode::kInvalidArgument, "wrap.pcd", "line 8"));
  EXPECT_NE(status.message().find("WIDTH x HEIGHT = 68719476736 x 268435456 exceeds"), std::string::npos)
      << status.message();
  // At the cap itself the header is fine (and the missing body is what fails).
  const std::string at_cap = "VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nWIDTH 68719476736\n"
                             "HEIGHT 1\nDATA binary\n";
  EXPECT_TRUE(IsErrorNaming(ParsePcd(at_cap, "cap.pcd").status(), StatusCode::kDataLoss, "cap.pcd", "offset"));
}

TEST(LzfTest, HandMadeStreamWithOverlappingBackReference) {
  // Literal "ab", then a back reference of length 6 at distance 2: "abababab".
  const std::string stream("\x01" "ab" "\x80\x01", 5);
  StatusOr<std::string> out = LzfDecompress(stream, 8, "lzf", 100);
  ASSERT_TRUE(out.ok()) << out.status().ToString();
  EXPECT_EQ(*out, "abababab");
  // Long reference (length code 7 + extra byte): literal "x", then 7+3+2 = 12 copies of it.
  const std::string long_ref("\x00" "x" "\xe0\x03\x00", 5);
  out = LzfDecompress(long_ref, 13, "lzf", 0);
  ASSERT_TRUE(out.ok()) << out.status().ToString();
  EXPECT_EQ(*out, std::string(13, 'x'));
  // Corruptions name the offset of the bad control byte (base offset + position).
  EXPECT_TRUE(IsErrorNaming(LzfDecompress(std::string("\x20\x05", 2), 8, "lzf", 100).status(),
                            StatusCode::kInvalidArgument, "lzf", "offset 100"));
  EXPECT_TRUE(IsErrorNaming(LzfDecompress(std::string("\x05" "ab", 3), 6, "lzf", 100).status(),
                            StatusCode::kDataLoss, "lzf", "offset 100"));
  EXPECT_TRUE(IsErrorNaming(LzfDecompress(stream, 7, "lzf", 0).status(), StatusCode::kInvalidArgument, "lzf"));
  EXPECT_TRUE(IsErrorNaming(LzfDecompress(stream, 9, "lzf", 0).status(), StatusCode::kDataLoss, "lzf"));
}

TEST(LzfTest, CompressRoundTripAndShrinks) {
  std::string data;
  for (int i = 0; i < 20000; ++i) data += static_cast<char>((i * 7) % 13 + (i / 1000));
  data += std::string(5000, '\0');
  const std::string packed = LzfCompress(data);
  EXPECT_LT(packed.size(), data.size() / 4);
  StatusOr<std::string> back = LzfDecompress(packed, data.size(), "lzf", 0);
  ASSERT_TRUE(back.ok()) << back.status().ToString();
  EXPECT_EQ(*back, data);
  EXPECT_EQ(*LzfDecompress(LzfCompress(""), 0, "lzf", 0), "");
  EXPECT_EQ(*LzfDecompress(LzfCompress("ab"), 2, "lzf", 0), "ab");
}

TEST(XzTest, RoundTripAndErrors) {
  const std::string data = "hello xz " + std::string(10000, 'z');
  StatusOr<std::string> packed = CompressXz(data);
  ASSERT_TRUE(packed.ok());
  EXPECT_TRUE(HasXzMagic(*packed));
  StatusOr<std::string> back = DecompressXz(*packed, "mem.xz");
  ASSERT_TRUE(back.ok()) << back.status().ToString();
  EXPECT_EQ(*back, data);
  EXPECT_TRUE(IsErrorNaming(DecompressXz(packed->substr(0, packed->size() / 2), "cut.xz").status(),
                            StatusCode::kDataLoss, "cut.xz"));
  EXPECT_TRUE(IsErrorNaming(DecompressXz("plain text", "plain.xz").status(), StatusCode::kInvalidArgument,
                            "plain.xz"));
  std::string corrupt = *packed;
  corrupt[corrupt.size() / 2] = static_cast<char>(corrupt[corrupt.size() / 2] ^ 0x55);
  EXPECT_FALSE(DecompressXz(corrupt, "corrupt.xz").ok());
  EXPECT_TRUE(IsErrorNaming(DecompressXz(*packed, "big.xz", 100).status(), StatusCode::kResourceExhausted,
                            "big.xz"));
}

}  // namespace
}  // namespace mapserver::readers
