// The CNN training samples (training/cnn/cnn_dataset.h) on hand-made scans: the pixel label is
// the truth of the point owning the pixel, an origin shift moves the points and their motion
// scores with them; and the .npy files the export writes read back.
#include "training/cnn/cnn_dataset.h"

#include <gtest/gtest.h>

#include <cmath>

#include "tests/testdata/testdata.h"
#include "training/cnn/npy_file.h"

namespace mapserver::training {
namespace {

readers::LabelledScan ScanOf(const std::vector<PointXYZI>& points, const std::vector<DynamicType>& truth,
                             const std::vector<uint8_t>& labelled) {
  readers::LabelledScan scan;
  scan.points_sensor = points;
  scan.truth = truth;
  scan.labelled = labelled;
  return scan;
}

int32_t PixelOf(double x, double y, double z, const dynamics::RangeImageConfig& c) {
  double r = 0.0;
  return dynamics::RangeImageProjector(c).Pixel(x, y, z, &r);
}

TEST(CnnDatasetTest, PixelLabelIsTheTruthOfTheClosestPointAndUnlabelledOrEmptyIsIgnore) {
  const dynamics::RangeImageConfig c;
  // Two points on one ray (the 5 m one owns the pixel), one unlabelled point elsewhere.
  const auto scan = ScanOf({{5.f, 0.f, -1.f, 0.5f}, {10.f, 0.f, -2.f, 0.1f}, {0.f, 8.f, -1.f, 0.2f}},
                           {DynamicType::kMoving, DynamicType::kStatic, DynamicType::kMovable}, {1, 1, 0});
  auto sample = BuildCnnSample(scan, {0.9f, 0.1f, 0.4f}, Eigen::Vector3d::Zero(), c);
  ASSERT_TRUE(sample.ok()) << sample.status().ToString();
  const int32_t px_near = PixelOf(5, 0, -1, c), px_side = PixelOf(0, 8, -1, c);
  ASSERT_EQ(px_near, PixelOf(10, 0, -2, c));
  const auto near = static_cast<size_t>(px_near), side = static_cast<size_t>(px_side);
  EXPECT_EQ(sample->labels[near], 2);  // moving, from the closer point
  EXPECT_FLOAT_EQ(sample->motion_pixels[near], 0.9f);
  EXPECT_EQ(sample->labels[side], kIgnoreLabel);  // not labelled
  EXPECT_FLOAT_EQ(sample->motion_pixels[side], 0.4f);
  size_t ignored = 0;
  for (uint8_t l : sample->labels) ignored += l == kIgnoreLabel;
  EXPECT_EQ(ignored, sample->image.pixels() - 1);

  const std::vector<float> planes = ExportPlanes(*sample);
  const size_t n = sample->image.pixels();
  ASSERT_EQ(planes.size(), kCnnExportChannels.size() * n);
  EXPECT_FLOAT_EQ(planes[1 * n + near], 0.3f);               // intensity: mean of both points
  EXPECT_FLOAT_EQ(planes[2 * n + near], -1.5f);              // height: mean z of both points
  EXPECT_FLOAT_EQ(planes[3 * n + near], std::sqrt(26.0f));   // range: the minimum
  EXPECT_FLOAT_EQ(planes[4 * n + near], 0.9f);               // precomp_motion of the owner
  EXPECT_FLOAT_EQ(planes[0 * n + near], sample->image.range_diff[near]);
}

TEST(CnnDatasetTest, OriginShiftMovesThePointsAndTheirMotionFollows) {
  const dynamics::RangeImageConfig c;
  const auto scan = ScanOf({{10.f, 0.f, -1.f, 0.5f}}, {DynamicType::kMovable}, {1});
  const Eigen::Vector3d shift(0.0, 1.0, 0.0);  // the sensor stands 1 m to the left
  auto sample = BuildCnnSample(scan, {0.7f}, shift, c);
  ASSERT_TRUE(sample.ok());
  const int32_t px = PixelOf(10, -1, -1, c);
  ASSERT_GE(px, 0);
  ASSERT_NE(px, PixelOf(10, 0, -1, c));
  const auto p = static_cast<size_t>(px);
  EXPECT_EQ(sample->image.point_of_pixel[p], 0);
  EXPECT_EQ(sample->labels[p], 1);
  EXPECT_FLOAT_EQ(sample->motion_pixels[p], 0.7f);
  EXPECT_NEAR(sample->image.range_m[p], std::sqrt(102.0), 1e-5);
}

TEST(CnnDatasetTest, MismatchedPerPointInputsAreInvalidArgument) {
  const auto scan = ScanOf({{10.f, 0.f, -1.f, 0.5f}}, {DynamicType::kStatic}, {1});
  auto sample = BuildCnnSample(scan, {}, Eigen::Vector3d::Zero(), dynamics::RangeImageConfig{});
  ASSERT_FALSE(sample.ok());
  EXPECT_EQ(sample.status().code(), StatusCode::kInvalidArgument);
}

TEST(CnnDatasetTest, NpyFilesReadBackAndBadOnesAreErrors) {
  const testdata::TempDir dir;
  const std::vector<float> values = {1.5f, -2.f, 3.25f, 0.f, 7.f, 8.f};
  ASSERT_TRUE(WriteNpyFloat32(dir.File("a.npy"), values, {2, 3}).ok());
  auto read = ReadNpyFloat32(dir.File("a.npy"));
  ASSERT_TRUE(read.ok()) << read.status().ToString();
  EXPECT_EQ(read->shape, (std::vector<size_t>{2, 3}));
  EXPECT_EQ(read->values, values);
  // The data starts at a multiple of 64 bytes (format 1.0).
  auto bytes = testdata::ReadFile(dir.File("a.npy"));
  ASSERT_TRUE(bytes.ok());
  EXPECT_EQ((bytes->size() - values.size() * sizeof(float)) % 64, 0u);

  EXPECT_EQ(WriteNpyFloat32(dir.File("b.npy"), values, {4, 2}).code(), StatusCode::kInvalidArgument);
  ASSERT_TRUE(testdata::WriteTruncatedCopy(dir.File("a.npy"), dir.File("t.npy"), bytes->size() - 4).ok());
  EXPECT_EQ(ReadNpyFloat32(dir.File("t.npy")).status().code(), StatusCode::kDataLoss);
  const std::vector<uint8_t> labels = {0, 1, 2, 3};
  ASSERT_TRUE(WriteNpyUint8(dir.File("l.npy"), labels, {4}).ok());
  EXPECT_EQ(ReadNpyFloat32(dir.File("l.npy")).status().code(), StatusCode::kInvalidArgument);
  EXPECT_EQ(ReadNpyFloat32(dir.File("none.npy")).status().code(), StatusCode::kNotFound);
}

}  // namespace
}  // namespace mapserver::training
