// PLY reader and writer on hand-written files (ascii, both binary byte orders).
#include <gtest/gtest.h>

#include <bit>

#include "readers/file_util.h"
#include "readers/ply.h"
#include "tests/readers/readers_test_util.h"
#include "tests/testdata/testdata.h"

namespace mapserver::readers {
namespace {

// A camera element before the vertices, a list property inside the vertex element, and faces
// after it: all must be skipped correctly.
const char kAsciiPly[] =
    "ply\n"
    "format ascii 1.0\n"
    "comment made by hand\n"
    "element camera 1\n"
    "property float fx\n"
    "property list uchar int ids\n"
    "element vertex 3\n"
    "property double x\n"
    "property float y\n"
    "property list uchar float extra\n"
    "property float z\n"
    "property uchar intensity\n"
    "element face 2\n"
    "property list uchar int vertex_indices\n"
    "property uchar flags\n"
    "end_header\n"
    "525.0 3 1 2 3\n"
    "1.5 -2 2 9.5 9.5 3.25 200\n"
    "0 0 0 1e3 12\n"
    "-1e-3 4 1 7 0.5 0\n"
    "3 0 1 2 1\n"
    "4 0 1 2 0 0\n";

template <typename T>
void Append(T v, bool big_endian, std::string* out) {
  std::string le;
  AppendLittleEndian(v, &le);
  if (big_endian) std::reverse(le.begin(), le.end());
  *out += le;
}

// The same content as kAsciiPly in binary.
std::string BinaryPly(bool big_endian) {
  std::string s = "ply\nformat ";
  s += big_endian ? "binary_big_endian" : "binary_little_endian";
  s += " 1.0\n";
  const std::string header(kAsciiPly);
  const size_t after_format = header.find("comment");
  s += header.substr(after_format, header.find("end_header\n") + 11 - after_format);
  Append(float{525.f}, big_endian, &s);
  Append(uint8_t{3}, big_endian, &s);
  for (int32_t id : {1, 2, 3}) Append(id, big_endian, &s);
  const double xs[3] = {1.5, 0.0, -1e-3};
  const float ys[3] = {-2.f, 0.f, 4.f};
  const std::vector<std::vector<float>> extras = {{9.5f, 9.5f}, {}, {7.f}};
  const float zs[3] = {3.25f, 1e3f, 0.5f};
  const uint8_t is[3] = {200, 12, 0};
  for (int i = 0; i < 3; ++i) {
    Append(xs[i], big_endian, &s);
    Append(ys[i], big_endian, &s);
    Append(static_cast<uint8_t>(extras[static_cast<size_t>(i)].size()), big_endian, &s);
    for (float e : extras[static_cast<size_t>(i)]) Append(e, big_endian, &s);
    Append(zs[i], big_endian, &s);
    Append(is[i], big_endian, &s);
  }
  Append(uint8_t{3}, big_endian, &s);
  for (int32_t v : {0, 1, 2}) Append(v, big_endian, &s);
  Append(uint8_t{1}, big_endian, &s);
  Append(uint8_t{4}, big_endian, &s);
  for (int32_t v : {0, 1, 2, 0}) Append(v, big_endian, &s);
  Append(uint8_t{0}, big_endian, &s);
  return s;
}

void ExpectHandMadeVertices(const StatusOr<Scan>& scan) {
  ASSERT_TRUE(scan.ok()) << scan.status().ToString();
  ASSERT_EQ(scan->size(), 3u);
  EXPECT_EQ(scan->points_sensor[0].x, 1.5f);
  EXPECT_EQ(scan->points_sensor[0].y, -2.f);
  EXPECT_EQ(scan->points_sensor[0].z, 3.25f);
  EXPECT_EQ(scan->points_sensor[0].intensity, 200.f);
  EXPECT_EQ(scan->points_sensor[1].z, 1000.f);
  EXPECT_EQ(scan->points_sensor[1].intensity, 12.f);
  EXPECT_EQ(scan->points_sensor[2].x, -1e-3f);
  EXPECT_EQ(scan->points_sensor[2].y, 4.f);
  EXPECT_EQ(scan->points_sensor[2].z, 0.5f);
  EXPECT_EQ(scan->points_sensor[2].intensity, 0.f);
}

TEST(PlyTest, AsciiWithOtherElementsAndListProperties) {
  ExpectHandMadeVertices(ParsePly(kAsciiPly, "hand.ply"));
  StatusOr<PlyVertexData> v = ParsePlyVertices(kAsciiPly, "hand.ply");
  ASSERT_TRUE(v.ok());
  EXPECT_EQ(v->names, (std::vector<std::string>{"x", "y", "z", "intensity"}));  // list skipped
}

TEST(PlyTest, BinaryLittleAndBigEndian) {
  testdata::TempDir tmp;
  for (bool big : {false, true}) {
    SCOPED_TRACE(big ? "big endian" : "little endian");
    const std::string path = tmp.File(big ? "be.ply" : "le.ply");
    ASSERT_TRUE(testdata::WriteFile(path, BinaryPly(big)).ok());
    ExpectHandMadeVertices(ReadPly(path));
    StatusOr<PlyVertexData> v = ReadPlyVertices(path);
    ASSERT_TRUE(v.ok());
    EXPECT_EQ(v->format, big ? PlyFormat::kBinaryBigEndian : PlyFormat::kBinaryLittleEndian);
  }
}

TEST(PlyTest, CutFilesFailWithOffsetOrLine) {
  testdata::TempDir tmp;
  const std::string binary = BinaryPly(false);
  // Cut inside the faces: the vertices are complete, but the file is not.
  ASSERT_TRUE(testdata::WriteFile(tmp.File("cut.ply"), binary.substr(0, binary.size() - 6)).ok());
  EXPECT_TRUE(IsErrorNaming(ReadPly(tmp.File("cut.ply")).status(), StatusCode::kDataLoss, tmp.File("cut.ply")));
  // Cut inside the vertices.
  const size_t body = binary.find("end_header\n") + 11;
  ASSERT_TRUE(testdata::WriteFile(tmp.File("cut2.ply"), binary.substr(0, body + 30)).ok());
  EXPECT_TRUE(IsErrorNaming(ReadPly(tmp.File("cut2.ply")).status(), StatusCode::kDataLoss,
                            tmp.File("cut2.ply"), "offset"));
  // ascii cut in the vertex lines.
  const std::string ascii(kAsciiPly);
  ASSERT_TRUE(testdata::WriteFile(tmp.File("cut.ascii.ply"), ascii.substr(0, ascii.find("-1e-3"))).ok());
  EXPECT_TRUE(IsErrorNaming(ReadPly(tmp.File("cut.ascii.ply")).status(), StatusCode::kDataLoss,
                            tmp.File("cut.ascii.ply"), "line"));
  // Header cut.
  EXPECT_TRUE(IsErrorNaming(ParsePly(ascii.substr(0, 40), "h.ply").status(), StatusCode::kDataLoss, "h.ply", "line"));
  // Malformed: a word where a number belongs, an unknown type.
  std::string bad = ascii;
  bad.replace(bad.find("0 0 0 1e3 12"), 12, "0 0 0 abc 12");
  EXPECT_TRUE(IsErrorNaming(ParsePly(bad, "b.ply").status(), StatusCode::kInvalidArgument, "b.ply", "line 19"));
  bad = ascii;
  bad.replace(bad.find("property float y"), 16, "property quad y");
  EXPECT_TRUE(IsErrorNaming(ParsePly(bad, "t.ply").status(), StatusCode::kInvalidArgument, "t.ply", "line 9"));
  EXPECT_TRUE(IsErrorNaming(ParsePly("plx\n", "m.ply").status(), StatusCode::kInvalidArgument, "m.ply", "line 1"));
}

TEST(PlyTest, WriteReadRoundTripOfNamedColumns) {
  testdata::TempDir tmp;
  std::vector<PlyColumn> columns;
  columns.push_back({"x", std::vector<float>{1.f, -2.5f, 3e5f}});
  columns.push_back({"y", std::vector<float>{0.f, 0.125f, -7.f}});
  columns.push_back({"z", std::vector<double>{1e-9, 2.0, -3.0}});
  columns.push_back({"intensity", std::vector<float>{0.5f, 0.25f, 0.99f}});
  columns.push_back({"label", std::vector<uint32_t>{0, 4000000000u, 7}});
  columns.push_back({"type", std::vector<uint8_t>{0, 1, 2}});
  columns.push_back({"count", std::vector<int32_t>{-5, 0, 5}});
  const std::string path = tmp.File("export.ply");
  ASSERT_TRUE(WritePlyBinary(path, columns).ok());
  StatusOr<PlyVertexData> v = ReadPlyVertices(path);
  ASSERT_TRUE(v.ok()) << v.status().ToString();
  ASSERT_EQ(v->count, 3u);
  EXPECT_EQ(v->names, (std::vector<std::string>{"x", "y", "z", "intensity", "label", "type", "count"}));
  EXPECT_EQ((*v->Column("x"))[2], 3e5);
  EXPECT_EQ((*v->Column("z"))[0], 1e-9);
  EXPECT_EQ((*v->Column("label"))[1], 4000000000.0);
  EXPECT_EQ((*v->Column("type"))[2], 2.0);
  EXPECT_EQ((*v->Column("count"))[0], -5.0);
  StatusOr<Scan> scan = ReadPly(path);
  ASSERT_TRUE(scan.ok());
  EXPECT_EQ(scan->points_sensor[1].y, 0.125f);
  EXPECT_EQ(scan->points_sensor[2].intensity, 0.99f);
  // A scan through its columns.
  Scan original;
  original.points_sensor = {{1, 2, 3, 0.5f}, {-4, -5, -6, 0.f}};
  original.ring = {3, 60};
  ASSERT_TRUE(WritePlyBinary(tmp.File("scan.ply"), PlyColumnsOfScan(original)).ok());
  StatusOr<Scan> back = ReadPly(tmp.File("scan.ply"));
  ASSERT_TRUE(back.ok());
  EXPECT_EQ(back->points_sensor[1].z, -6.f);
  EXPECT_EQ(back->ring, original.ring);
  // Columns of different lengths are refused.
  columns[1] = {"y", std::vector<float>{0.f}};
  EXPECT_EQ(WritePlyBinary(tmp.File("bad.ply"), columns).code(), StatusCode::kInvalidArgument);
}

// Found by tests/fuzz/ply_fuzzer (docs/fuzzing.md): an element with a count but no properties
// takes no bytes, so no file length bounded its count and the body parsers looped through up to
// 2^36 empty elements (the fuzzer's input, 40029299999 of them, ran into its 10 s timeout).
TEST(PlyTest, FuzzElementWithACountButNoPropertiesIsInvalidNamingIt) {
  for (const std::string format : {"ascii", "binary_little_endian"}) {
    for (const std::string count : {"3", "040029299999"}) {
      SCOPED_TRACE(format + ", " + count);
      const std::string ply = "ply\nformat " + format + " 1.0\nelement vertex " + count +
                              "\nelement other 1\nproperty float x\nend_header\n";
      const Status status = ParsePlyVertices(ply, "empty.ply").status();
      EXPECT_TRUE(IsErrorNaming(status, StatusCode::kInvalidArgument, "empty.ply", "line 3"));
      EXPECT_NE(status.message().find("element 'vertex' declares " + std::to_string(std::stoull(count)) +
                                      " elements but no properties"),
                std::string::npos)
          << status.message();
    }
  }
  // Declared but absent elements without properties stay valid (some writers emit `element face 0`).
  const std::string no_faces = "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\n"
                               "property float z\nelement face 0\nend_header\n1 2 3\n";
  StatusOr<Scan> scan = ParsePly(no_faces, "faces.ply");
  ASSERT_TRUE(scan.ok()) << scan.status().ToString();
  EXPECT_EQ(scan->points_sensor[0].z, 3.f);
}

// Found by tests/fuzz/ply_fuzzer (docs/fuzzing.md): an ascii list count was cast to int64_t
// before its range was checked, undefined for 1.1e114 (the fuzzer's value) or NaN. GCC builds
// happened to reject these anyway, so this test pins the error; run_fuzz.sh replays the same
// input under UBSan, where the old order aborted.
TEST(PlyTest, FuzzAsciiListCountOutOfRangeIsInvalidNamingTheList) {
  for (const std::string count : {"1.1e114", "nan", "-1", "2.5", "1e4"}) {
    SCOPED_TRACE(count);
    const std::string ply = "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\n"
                            "property float z\nproperty list uchar int ids\nend_header\n1 2 3 " + count + " 7\n";
    const Status status = ParsePlyVertices(ply, "list.ply").status();
    EXPECT_TRUE(IsErrorNaming(status, StatusCode::kInvalidArgument, "list.ply", "line 9"));
    EXPECT_NE(status.message().find("bad count of list 'ids'"), std::string::npos) << status.message();
  }
  const std::string one = "ply\nformat ascii 1.0\nelement vertex 1\nproperty float x\nproperty float y\n"
                          "property float z\nproperty list uchar int ids\nend_header\n1 2 3 1 7\n";
  EXPECT_TRUE(ParsePly(one, "list.ply").ok());
}

}  // namespace
}  // namespace mapserver::readers
