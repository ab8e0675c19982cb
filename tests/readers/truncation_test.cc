// Truncated and malformed copies of real files: every reader fails with a status that names the
// file and where it went wrong, and nothing crashes.
#include <gtest/gtest.h>

#include <cstdio>
#include <filesystem>
#include <random>

#include "readers/file_util.h"
#include "readers/kitti_boxes.h"
#include "readers/kitti_calib.h"
#include "readers/kitti_odometry.h"
#include "readers/kitti_oxts.h"
#include "readers/kitti_tracking.h"
#include "readers/kitti_velodyne.h"
#include "readers/pcd.h"
#include "readers/ply.h"
#include "readers/semantic_kitti.h"
#include "readers/squeezeseg_npy.h"
#include "tests/readers/readers_test_util.h"
#include "tests/testdata/testdata.h"

namespace mapserver::readers {
namespace {

using testdata::DataPath;
using testdata::TempDir;
using testdata::WriteTruncatedCopy;

// A copy of `src` whose text has `from` replaced by `to` (first occurrence).
std::string EditedCopy(const TempDir& tmp, const std::string& src, const std::string& name,
                       const std::string& from, const std::string& to) {
  StatusOr<std::string> text = testdata::ReadFile(src);
  EXPECT_TRUE(text.ok());
  if (!text.ok()) return "";
  const size_t at = text->find(from);
  EXPECT_NE(at, std::string::npos) << from;
  if (at != std::string::npos) text->replace(at, from.size(), to);
  const std::string dst = tmp.File(name);
  EXPECT_TRUE(testdata::WriteFile(dst, *text).ok());
  return dst;
}

TEST(TruncationTest, VelodyneBinCutMidRecord) {
  TempDir tmp;
  const std::string dst = tmp.File("000000.bin");
  ASSERT_TRUE(WriteTruncatedCopy(DataPath("kitti00-semantic-mini/velodyne/000000.bin"), dst, 1000 * 16 + 7).ok());
  const Status s = ReadKittiVelodyneBin(dst).status();
  EXPECT_TRUE(IsErrorNaming(s, StatusCode::kDataLoss, dst, "byte offset 16000"));
  // Cut at a record boundary is a valid (shorter) scan.
  ASSERT_TRUE(WriteTruncatedCopy(DataPath("kitti00-semantic-mini/velodyne/000000.bin"), dst, 1000 * 16).ok());
  StatusOr<Scan> ok = ReadKittiVelodyneBin(dst);
  ASSERT_TRUE(ok.ok());
  EXPECT_EQ(ok->size(), 1000u);
}

TEST(TruncationTest, LabelCut) {
  TempDir tmp;
  const std::string dst = tmp.File("000000.label");
  ASSERT_TRUE(WriteTruncatedCopy(DataPath("kitti00-semantic-mini/labels/000000.label"), dst, 4 * 5000 + 2).ok());
  EXPECT_TRUE(IsErrorNaming(ReadSemanticKittiLabels(dst).status(), StatusCode::kDataLoss, dst, "byte offset 20000"));
  ASSERT_TRUE(WriteTruncatedCopy(DataPath("kitti00-semantic-mini/labels/000000.label"), dst, 4 * 5000).ok());
  EXPECT_TRUE(IsErrorNaming(ReadSemanticKittiLabels(dst, 124668).status(), StatusCode::kDataLoss, dst, "offset"));
}

TEST(TruncationTest, PcdCutInTheData) {
  TempDir tmp;
  StatusOr<std::string> pcd = testdata::UnpackXzToDir(DataPath("kitti-tracking-0000/pcd/0000000061.pcd.xz"), tmp.path());
  ASSERT_TRUE(pcd.ok()) << pcd.status().ToString();
  StatusOr<std::string> bytes = testdata::ReadFile(*pcd);
  ASSERT_TRUE(bytes.ok());
  StatusOr<PcdHeader> header = ParsePcdHeader(*bytes, *pcd);
  ASSERT_TRUE(header.ok());
  const std::string dst = tmp.File("cut.pcd");
  ASSERT_TRUE(WriteTruncatedCopy(*pcd, dst, header->data_offset + 16 * 5000 + 9).ok());
  EXPECT_TRUE(IsErrorNaming(ReadPcd(dst).status(), StatusCode::kDataLoss, dst,
                            "byte offset " + std::to_string(header->data_offset + 16 * 5000)));
  EXPECT_TRUE(IsErrorNaming(ReadKittiTrackingScan(dst).status(), StatusCode::kDataLoss, dst, "offset"));
  // Cut in the header.
  ASSERT_TRUE(WriteTruncatedCopy(*pcd, dst, 60).ok());
  EXPECT_TRUE(IsErrorNaming(ReadPcd(dst).status(), StatusCode::kDataLoss, dst, "offset"));
  // The padding may go (only the N x 16 data bytes are needed) ...
  ASSERT_TRUE(WriteTruncatedCopy(*pcd, dst, header->data_offset + 16 * header->points).ok());
  EXPECT_TRUE(ReadPcd(dst).ok());
  // ... but not one byte more.
  ASSERT_TRUE(WriteTruncatedCopy(*pcd, dst, header->data_offset + 16 * header->points - 1).ok());
  EXPECT_TRUE(IsErrorNaming(ReadPcd(dst).status(), StatusCode::kDataLoss, dst, "offset"));
  // A cut .xz.
  const std::string xz = tmp.File("cut.pcd.xz");
  ASSERT_TRUE(WriteTruncatedCopy(DataPath("kitti-tracking-0000/pcd/0000000061.pcd.xz"), xz, 100000).ok());
  EXPECT_TRUE(IsErrorNaming(ReadPcd(xz).status(), StatusCode::kDataLoss, xz, "offset"));
  // Compressed PCD cut.
  StatusOr<Scan> scan = ReadPcd(*pcd);
  ASSERT_TRUE(scan.ok());
  ASSERT_TRUE(WritePcdBinaryCompressed(tmp.File("c.pcd"), *scan).ok());
  StatusOr<std::string> compressed = testdata::ReadFile(tmp.File("c.pcd"));
  ASSERT_TRUE(compressed.ok());
  ASSERT_TRUE(WriteTruncatedCopy(tmp.File("c.pcd"), dst, compressed->size() / 2).ok());
  EXPECT_TRUE(IsErrorNaming(ReadPcd(dst).status(), StatusCode::kDataLoss, dst, "offset"));
}

TEST(TruncationTest, PlyCut) {
  TempDir tmp;
  Scan scan;
  for (int i = 0; i < 100; ++i) scan.points_sensor.push_back({static_cast<float>(i), 0.f, 1.f, 0.5f});
  const std::string src = tmp.File("full.ply");
  ASSERT_TRUE(WritePlyBinary(src, PlyColumnsOfScan(scan)).ok());
  const std::string dst = tmp.File("cut.ply");
  ASSERT_TRUE(WriteTruncatedCopy(src, dst, std::filesystem::file_size(src) - 5).ok());
  EXPECT_TRUE(IsErrorNaming(ReadPly(dst).status(), StatusCode::kDataLoss, dst, "offset"));
}

TEST(TruncationTest, NpyCut) {
  TempDir tmp;
  const std::string src = DataPath("squeezeseg-kitti-raw/samples/2011_09_26_0001_0000000030.npy");
  const std::string dst = tmp.File("cut.npy");
  ASSERT_TRUE(WriteTruncatedCopy(src, dst, 80 + 4 * 1000 + 3).ok());
  EXPECT_TRUE(IsErrorNaming(ReadSqueezeSegNpy(dst).status(), StatusCode::kDataLoss, dst, "byte offset 4080"));
  ASSERT_TRUE(WriteTruncatedCopy(src, dst, 50).ok());  // inside the header
  EXPECT_TRUE(IsErrorNaming(ReadSqueezeSegNpy(dst).status(), StatusCode::kDataLoss, dst, "offset"));
  ASSERT_TRUE(WriteTruncatedCopy(src, dst, 3).ok());  // inside the magic
  EXPECT_TRUE(IsErrorNaming(ReadSqueezeSegNpy(dst).status(), StatusCode::kDataLoss, dst, "offset"));
}

// A copy of an OXTS folder (only the first `n` records) where record `broken` has `content`.
std::string OxtsCopy(const TempDir& tmp, int n, int broken, const std::string& content) {
  const std::string src = DataPath("kitti-tracking-0000/oxts_2011_09_26_drive_0005");
  const std::string dir = tmp.File("oxts");
  std::filesystem::create_directories(dir + "/data");
  StatusOr<std::string> times = testdata::ReadFile(src + "/timestamps.txt");
  EXPECT_TRUE(times.ok());
  std::string first;
  size_t pos = 0;
  for (int i = 0; i < n; ++i) {
    const size_t end = times->find('\n', pos);
    first += times->substr(pos, end + 1 - pos);
    pos = end + 1;
  }
  EXPECT_TRUE(testdata::WriteFile(dir + "/timestamps.txt", first).ok());
  for (int i = 0; i < n; ++i) {
    char name[32];
    std::snprintf(name, sizeof(name), "/data/%010d.txt", i);
    StatusOr<std::string> line = testdata::ReadFile(src + name);
    EXPECT_TRUE(line.ok());
    EXPECT_TRUE(testdata::WriteFile(dir + name, i == broken ? content : *line).ok());
  }
  return dir;
}

TEST(TruncationTest, OxtsDataFileWithAMissingField) {
  TempDir tmp;
  StatusOr<std::string> line = testdata::ReadFile(DataPath("kitti-tracking-0000/oxts_2011_09_26_drive_0005/data/0000000002.txt"));
  ASSERT_TRUE(line.ok());
  // Drop the 7th field (vn).
  std::string missing;
  size_t field = 0;
  for (const TextToken& t : SplitLines(*line)[0].Tokens()) {
    if (field++ != 6) missing += std::string(t.text) + " ";
  }
  missing += "\n";
  std::string dir = OxtsCopy(tmp, 4, 2, missing);
  const std::string broken = dir + "/data/0000000002.txt";
  EXPECT_TRUE(IsErrorNaming(ReadKittiOxtsDir(dir).status(), StatusCode::kInvalidArgument, broken, "line 1"));
  // Cut mid-line (no newline): DATA_LOSS.
  std::filesystem::remove_all(dir);
  dir = OxtsCopy(tmp, 4, 2, line->substr(0, 100));
  EXPECT_TRUE(IsErrorNaming(ReadKittiOxtsDir(dir).status(), StatusCode::kDataLoss, broken, "offset"));
  // A non-number.
  std::filesystem::remove_all(dir);
  dir = OxtsCopy(tmp, 4, 2, "49.0 x" + line->substr(line->find(' ', 3)));
  EXPECT_TRUE(IsErrorNaming(ReadKittiOxtsDir(dir).status(), StatusCode::kInvalidArgument, broken, "byte offset 5"));
  // A missing data file.
  std::filesystem::remove_all(dir);
  dir = OxtsCopy(tmp, 4, -1, "");
  std::filesystem::remove(dir + "/data/0000000003.txt");
  EXPECT_TRUE(IsErrorNaming(ReadKittiOxtsDir(dir).status(), StatusCode::kNotFound, dir + "/data/0000000003.txt"));
  // A bad time stamp.
  const std::string ts = EditedCopy(tmp, DataPath("kitti-tracking-0000/oxts_2011_09_26_drive_0005/timestamps.txt"),
                                    "timestamps.txt", "13:04:32.459792166", "13:04:3x.459792166");
  EXPECT_TRUE(IsErrorNaming(ReadKittiTimestamps(ts).status(), StatusCode::kInvalidArgument, ts, "line 2"));
  EXPECT_TRUE(IsErrorNaming(ReadKittiOxtsDir(tmp.File("nowhere")).status(), StatusCode::kNotFound, "nowhere"));
}

TEST(TruncationTest, CalibMissingAKey) {
  TempDir tmp;
  const std::string src = DataPath("kitti-tracking-0000/calib/0000.txt");
  const std::string no_tr = EditedCopy(tmp, src, "no_tr.txt", "Tr_velo_to_cam:", "Tr_velo_to_xxx:");
  const Status s = ReadKittiCalib(no_tr).status();
  EXPECT_TRUE(IsErrorNaming(s, StatusCode::kInvalidArgument, no_tr, "offset"));
  EXPECT_NE(s.message().find("Tr_velo_to_cam"), std::string::npos) << s.message();
  const std::string no_r0 = EditedCopy(tmp, src, "no_r0.txt", "R0_rect:", "R9_rect:");
  EXPECT_TRUE(IsErrorNaming(ReadKittiCalib(no_r0).status(), StatusCode::kInvalidArgument, no_r0, "R0_rect"));
  // A key with too few numbers names its line.
  const std::string short_p2 = EditedCopy(tmp, src, "short.txt", "4.485728000000e+01 ", "");
  EXPECT_TRUE(IsErrorNaming(ReadKittiCalib(short_p2).status(), StatusCode::kInvalidArgument, short_p2, "line 3"));
  // A needed key with a word among its numbers names line and offset of the word.
  const std::string word = EditedCopy(tmp, src, "word.txt", "9.999239000000e-01", "9.999239000000e-0l");
  EXPECT_TRUE(IsErrorNaming(ReadKittiCalib(word).status(), StatusCode::kInvalidArgument, word, "line 5"));
  // The odometry calib without `Tr`.
  const std::string odo = EditedCopy(tmp, DataPath("kitti00-semantic-mini/calib.txt"), "calib.txt", "Tr:", "Tx:");
  EXPECT_TRUE(IsErrorNaming(ReadKittiOdometryCalib(odo).status(), StatusCode::kInvalidArgument, odo, "offset"));
  // Cut inside the last line.
  const std::string cut = tmp.File("cut.txt");
  ASSERT_TRUE(WriteTruncatedCopy(src, cut, std::filesystem::file_size(src) - 40).ok());
  EXPECT_TRUE(IsErrorNaming(ReadKittiCalib(cut).status(), StatusCode::kDataLoss, cut, "line 7"));
  // Calib without Tr_imu_to_velo is fine for boxes, not for a tracking sequence.
  const std::string no_imu = EditedCopy(tmp, src, "no_imu.txt", "Tr_imu_to_velo:", "Comment:");
  StatusOr<KittiCalib> calib = ReadKittiCalib(no_imu);
  ASSERT_TRUE(calib.ok()) << calib.status().ToString();
  EXPECT_FALSE(calib->T_velo_imu.has_value());
}

TEST(TruncationTest, PosesLineWith11Numbers) {
  TempDir tmp;
  const std::string src = DataPath("kitti00-semantic-mini/poses.txt");
  const std::string bad = EditedCopy(tmp, src, "poses.txt", " 8.586941e-01\n", "\n");
  EXPECT_TRUE(IsErrorNaming(ReadKittiOdometryPoses(bad).status(), StatusCode::kInvalidArgument, bad, "line 2"));
  const std::string word = EditedCopy(tmp, src, "poses2.txt", "8.586941e-01", "8.58694le-01");
  EXPECT_TRUE(IsErrorNaming(ReadKittiOdometryPoses(word).status(), StatusCode::kInvalidArgument, word, "line 2"));
  const std::string cut = tmp.File("cut.txt");
  ASSERT_TRUE(WriteTruncatedCopy(src, cut, std::filesystem::file_size(src) - 30).ok());
  EXPECT_TRUE(IsErrorNaming(ReadKittiOdometryPoses(cut).status(), StatusCode::kDataLoss, cut, "line 6"));
}

TEST(TruncationTest, BoxLabelsCutAndMalformed) {
  TempDir tmp;
  const std::string src = DataPath("kitti-tracking-0000/label_02/0000.txt");
  const std::string cut = tmp.File("0000.txt");
  ASSERT_TRUE(WriteTruncatedCopy(src, cut, 5000).ok());
  EXPECT_TRUE(IsErrorNaming(ReadKittiTrackingLabels(cut).status(), StatusCode::kDataLoss, cut, "line"));
  const std::string bad = EditedCopy(tmp, src, "bad.txt", "0 0 Van", "0 zero Van");
  EXPECT_TRUE(IsErrorNaming(ReadKittiTrackingLabels(bad).status(), StatusCode::kInvalidArgument, bad, "line 3"));
  const std::string obj = EditedCopy(tmp, DataPath("kitti-object-2frames/label_2/000002.txt"), "obj.txt", "34.38", "");
  EXPECT_TRUE(IsErrorNaming(ReadKittiObjectLabels(obj).status(), StatusCode::kInvalidArgument, obj, "line 2"));
}

// Every prefix length of small real files: readers return an error or a value, never crash.
TEST(TruncationTest, EveryPrefixOfSmallFilesIsHandled) {
  TempDir tmp;
  const std::string calib = DataPath("kitti-object-2frames/calib/000002.txt");
  const std::string labels = DataPath("kitti-object-2frames/label_2/000002.txt");
  const std::string poses = DataPath("kitti00-semantic-mini/poses.txt");
  StatusOr<std::string> c = testdata::ReadFile(calib);
  StatusOr<std::string> l = testdata::ReadFile(labels);
  StatusOr<std::string> p = testdata::ReadFile(poses);
  ASSERT_TRUE(c.ok() && l.ok() && p.ok());
  size_t failures = 0;
  for (size_t n = 0; n < c->size(); n += 7) failures += !ParseKittiCalib(c->substr(0, n), "c").ok();
  for (size_t n = 0; n < l->size(); ++n) (void)ParseKittiObjectLabels(l->substr(0, n), "l");
  for (size_t n = 0; n < p->size(); ++n) (void)ParseKittiOdometryPoses(p->substr(0, n), "p");
  EXPECT_GT(failures, 0u);
  // PCD / PLY / npy headers cut anywhere.
  const std::string pcd = EncodePcd(Scan{{{1, 2, 3, 4}}, {}, 0.0, ""}, PcdDataFormat::kAscii);
  for (size_t n = 0; n + 1 < pcd.size(); ++n) EXPECT_FALSE(ParsePcd(pcd.substr(0, n), "x.pcd").ok()) << n;
  StatusOr<std::string> npy = testdata::ReadFile(DataPath("squeezeseg-kitti-raw/samples/2011_09_26_0001_0000000010.npy"));
  ASSERT_TRUE(npy.ok());
  for (size_t n = 0; n < 200; ++n) EXPECT_FALSE(ParseSqueezeSegNpy(npy->substr(0, n), "x.npy").ok()) << n;
}

// Random byte corruptions of small files in every format (fixed seed): no crash, no hang, and
// errors carry the file name. Run under the sanitizer build to catch memory errors.
TEST(TruncationTest, RandomCorruptionsNeverCrash) {
  Scan scan;
  for (int i = 0; i < 40; ++i) scan.points_sensor.push_back({0.1f * static_cast<float>(i), 2.f, -1.f, 0.5f});
  scan.ring.assign(40, 3);
  std::vector<std::string> inputs = {EncodePcd(scan, PcdDataFormat::kAscii),
                                     EncodePcd(scan, PcdDataFormat::kBinary),
                                     EncodePcd(scan, PcdDataFormat::kBinaryCompressed)};
  StatusOr<std::string> ply = EncodePlyBinary(PlyColumnsOfScan(scan));
  ASSERT_TRUE(ply.ok());
  inputs.push_back(*ply);
  inputs.push_back(
      "ply\nformat ascii 1.0\nelement vertex 2\nproperty float x\nproperty float y\nproperty float z\n"
      "property list uchar int l\nelement face 1\nproperty list uchar int v\nend_header\n"
      "1 2 3 2 4 5\n4 5 6 0\n3 0 1 1\n");
  StatusOr<std::string> calib = testdata::ReadFile(DataPath("kitti-object-2frames/calib/000002.txt"));
  StatusOr<std::string> npy = testdata::ReadFile(DataPath("squeezeseg-kitti-raw/samples/2011_09_26_0001_0000000010.npy"));
  ASSERT_TRUE(calib.ok() && npy.ok());
  std::mt19937 rng(12345);
  size_t errors = 0;
  size_t runs = 0;
  const auto check = [&](const Status& s, const char* name) {
    ++runs;
    if (s.ok()) return;
    ++errors;
    EXPECT_NE(s.message().find(name), std::string::npos) << s.message();
  };
  for (int iter = 0; iter < 400; ++iter) {
    for (size_t k = 0; k < inputs.size() + 2; ++k) {
      std::string data = k < inputs.size() ? inputs[k] : (k == inputs.size() ? *calib : npy->substr(0, 2000));
      const int edits = 1 + static_cast<int>(rng() % 4);
      for (int e = 0; e < edits; ++e) {
        const size_t at = rng() % data.size();
        switch (rng() % 3) {
          case 0: data[at] = static_cast<char>(rng() % 256); break;
          case 1: data.erase(at, 1 + rng() % 8); break;
          default: data.insert(at, 1, "0123456789 \n-.e"[rng() % 16]); break;
        }
        if (data.empty()) data.push_back('x');  // not `= "x"`: GCC 12 -O3 warns falsely (-Wrestrict, bug 105329)
      }
      if (k < 3) check(ParsePcd(data, "f.pcd").status(), "f.pcd");
      else if (k < inputs.size()) check(ParsePly(data, "f.ply").status(), "f.ply");
      else if (k == inputs.size()) check(ParseKittiCalib(data, "f.txt").status(), "f.txt");
      else check(ParseSqueezeSegNpy(data, "f.npy").status(), "f.npy");
    }
  }
  EXPECT_GT(errors, runs / 4);  // most corruptions are noticed
}

}  // namespace
}  // namespace mapserver::readers
