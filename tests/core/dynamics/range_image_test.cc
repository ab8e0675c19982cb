#include "server/core/dynamics/range_image.h"

#include <gtest/gtest.h>

#include <cmath>
#include <numbers>

#include "readers/kitti_velodyne.h"
#include "tests/testdata/testdata.h"

namespace mapserver::dynamics {
namespace {

// A point at the centre of pixel (row, col) of `c` at range r.
PointXYZI AtPixel(const RangeImageConfig& c, int row, int col, double r, float intensity = 0.f) {
  const double deg = std::numbers::pi / 180.0;
  const double fov = (c.fov_up_deg - c.fov_down_deg) * deg;
  const double pitch = c.fov_up_deg * deg - (row + 0.5) * fov / c.height;
  const double yaw = std::numbers::pi * (1.0 - 2.0 * (col + 0.5) / c.width);
  return {static_cast<float>(r * std::cos(pitch) * std::cos(yaw)),
          static_cast<float>(r * std::cos(pitch) * std::sin(yaw)),
          static_cast<float>(r * std::sin(pitch)), intensity};
}

TEST(RangeImageTest, RejectsBadConfig) {
  RangeImageConfig c;
  c.width = 0;
  EXPECT_FALSE(ProjectToRangeImage({}, c).ok());
  c = RangeImageConfig{};
  c.fov_up_deg = -30;
  auto r = ProjectToRangeImage({}, c);
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().message().find("fov"), std::string::npos);
}

TEST(RangeImageTest, ForwardPointsLandInTheMiddleColumnAndShareAPixel) {
  const RangeImageConfig c;  // 64 x 2048, +2 .. -24.8 deg
  const std::vector<PointXYZI> pts{{10.f, 0.f, 0.f, 0.2f}, {12.f, 0.f, 0.f, 0.6f}, {0.f, 0.f, 0.f, 0.f}};
  auto img = ProjectToRangeImage(pts, c);
  ASSERT_TRUE(img.ok());
  const int row = static_cast<int>(std::floor(2.0 / 26.8 * 64));
  const int32_t px = row * c.width + c.width / 2;
  EXPECT_EQ(img->pixel_of_point[0], px);
  EXPECT_EQ(img->pixel_of_point[1], px);
  EXPECT_EQ(img->pixel_of_point[2], -1);  // the origin has no direction
  const size_t p = static_cast<size_t>(px);
  EXPECT_EQ(img->point_of_pixel[p], 0);   // the closer point owns the pixel
  EXPECT_FLOAT_EQ(img->range_m[p], 10.f);           // eq. 5.1: minimum
  EXPECT_NEAR(img->intensity[p], 0.4f, 1e-6);       // eq. 5.2: mean
  EXPECT_NEAR(img->height_m[p], 0.f, 1e-6);
  EXPECT_EQ(img->points_in_pixel[p], 2u);
  // Back-projection: both points get their pixel's value, the unprojected one the fallback.
  const auto back = BackProject<float>(*img, img->range_m, -1.f);
  EXPECT_EQ(back, (std::vector<float>{10.f, 10.f, -1.f}));
}

TEST(RangeImageTest, HeightAndRangeDiffOnAHandMadeImage) {
  RangeImageConfig c;
  c.height = 3;
  c.width = 8;
  c.fov_up_deg = 15;
  c.fov_down_deg = -15;
  std::vector<PointXYZI> pts;
  for (int row = 0; row < 3; ++row)
    for (int col = 0; col < 8; ++col) pts.push_back(AtPixel(c, row, col, (row == 1 && col == 4) ? 5.0 : 4.0));
  auto img = ProjectToRangeImage(pts, c);
  ASSERT_TRUE(img.ok());
  for (size_t i = 0; i < pts.size(); ++i) EXPECT_EQ(img->pixel_of_point[i], static_cast<int32_t>(i));
  EXPECT_NEAR(img->range_diff[1 * 8 + 4], 8.0 * 1.0 / 7.0, 1e-5);  // eq. 5.3, all 8 neighbours
  EXPECT_NEAR(img->range_diff[0 * 8 + 4], 1.0 / 4.0, 1e-5);        // top row: 5 neighbours
  EXPECT_NEAR(img->range_diff[1 * 8 + 0], 0.0, 1e-6);              // no deviating neighbour
  EXPECT_NEAR(img->range_diff[1 * 8 + 3], 1.0 / 7.0, 1e-5);
  // Height: z of a point at pitch +10 deg and range 4.
  EXPECT_NEAR(img->height_m[0], 4.0 * std::sin(10.0 * std::numbers::pi / 180.0), 1e-5);
  // Columns wrap around: pixel (1, 7) sees column 0 as a neighbour, all at range 4.
  EXPECT_NEAR(img->range_diff[1 * 8 + 7], 0.0, 1e-6);
}

TEST(RangeImageTest, RowsComeFromTheRingsWhenConfiguredInEitherOrder) {
  // Three synthetic points at the same elevation, on rings 0, 5 and 16 of a 16-row image.
  RangeImageConfig c;
  c.height = 16;
  c.width = 8;
  const std::vector<PointXYZI> points = {{10.f, 0.f, 0.f, 0.f}, {0.f, 10.f, 0.f, 0.f}, {-10.f, 0.f, 0.f, 0.f}};
  const std::vector<uint16_t> rings = {0, 5, 16};
  const auto rows_of = [&](const RangeImageConfig& config, std::span<const uint16_t> r) {
    auto img = ProjectToRangeImage(points, config, r);
    EXPECT_TRUE(img.ok());
    std::vector<int> rows;
    for (const int32_t px : img->pixel_of_point) rows.push_back(px < 0 ? -1 : px / config.width);
    return rows;
  };
  const std::vector<int> by_elevation = rows_of(c, rings);  // rows = elevation: rings ignored
  EXPECT_EQ(by_elevation[0], by_elevation[1]);
  EXPECT_EQ(by_elevation[0], by_elevation[2]);
  c.rows = kRowsFromRingTopFirst;
  EXPECT_EQ(rows_of(c, rings), (std::vector<int>{0, 5, -1}));  // ring 16 is beyond the rows
  c.rows = kRowsFromRingBottomFirst;
  EXPECT_EQ(rows_of(c, rings), (std::vector<int>{15, 10, -1}));
  EXPECT_EQ(rows_of(c, {}), by_elevation);  // a frame without rings: the elevation
  c.rows = "ring";
  EXPECT_EQ(ProjectToRangeImage(points, c).status().code(), StatusCode::kInvalidArgument);
}

TEST(RangeImageTest, RepeatRowsShowsEachSensorRowAsFactorModelRows) {
  // A synthetic 2-row sensor image, each row repeated 4 times (an 8-row model).
  RangeImageConfig c;
  c.height = 2;
  c.width = 8;
  const std::vector<PointXYZI> points = {{10.f, 0.f, 0.f, 0.25f}, {10.f, 0.f, -2.5f, 0.75f}, {0.f, 0.f, 0.f, 0.f}};
  auto projected = ProjectToRangeImage(points, c);
  ASSERT_TRUE(projected.ok());
  const RangeImage sensor = std::move(*projected);
  ASSERT_GE(sensor.pixel_of_point[0], 0);
  ASSERT_GE(sensor.pixel_of_point[1], 0);
  ASSERT_EQ(sensor.pixel_of_point[2], -1);
  const RangeImage up = RepeatRows(sensor, 4);
  ASSERT_EQ(up.height, 8);
  ASSERT_EQ(up.width, 8);
  ASSERT_EQ(up.pixels(), 64u);
  ASSERT_EQ(up.range_m.size(), 64u);
  for (int row = 0; row < 8; ++row) {
    for (int col = 0; col < 8; ++col) {
      const size_t from = static_cast<size_t>((row / 4) * 8 + col), to = static_cast<size_t>(row * 8 + col);
      EXPECT_EQ(up.range_m[to], sensor.range_m[from]);
      EXPECT_EQ(up.intensity[to], sensor.intensity[from]);
      EXPECT_EQ(up.point_of_pixel[to], sensor.point_of_pixel[from]);
    }
  }
  for (size_t i = 0; i < 2; ++i) {
    const int32_t px = sensor.pixel_of_point[i];
    EXPECT_EQ(up.pixel_of_point[i], (px / 8) * 4 * 8 + px % 8);
    EXPECT_EQ(up.point_of_pixel[static_cast<size_t>(up.pixel_of_point[i])], static_cast<int32_t>(i));
  }
  EXPECT_EQ(up.pixel_of_point[2], -1);
  const std::vector<float> scores = {1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15, 16};
  const std::vector<float> scores_up = RepeatRows(scores, 2, 8, 4);
  ASSERT_EQ(scores_up.size(), 64u);
  EXPECT_EQ(scores_up[3 * 8 + 5], 6.f);
  EXPECT_EQ(scores_up[4 * 8 + 5], 14.f);
}

TEST(RangeImageTest, RealKittiFramesRoundTrip) {
  for (int f = 0; f < 6; ++f) {
    char name[64];
    std::snprintf(name, sizeof(name), "kitti00-semantic-mini/velodyne/%06d.bin", f);
    auto scan = readers::ReadKittiVelodyneBin(testdata::DataPath(name));
    ASSERT_TRUE(scan.ok()) << scan.status().ToString();
    auto img = ProjectToRangeImage(scan->points_sensor, RangeImageConfig{});
    ASSERT_TRUE(img.ok());
    size_t projected = 0;
    for (size_t i = 0; i < scan->size(); ++i) {
      const int32_t px = img->pixel_of_point[i];
      if (px < 0) continue;
      ++projected;
      const PointXYZI& p = scan->points_sensor[i];
      const float r = std::sqrt(p.x * p.x + p.y * p.y + p.z * p.z);
      // Every point lies at or beyond its pixel's range; the owner exactly at it.
      EXPECT_GE(r + 1e-4f, img->range_m[static_cast<size_t>(px)]);
      if (img->point_of_pixel[static_cast<size_t>(px)] == static_cast<int32_t>(i)) {
        EXPECT_FLOAT_EQ(img->range_m[static_cast<size_t>(px)], r);
      }
    }
    EXPECT_GT(projected, scan->size() * 99 / 100);
    const double share = img->ShareOfPointsOwningTheirPixel();
    RecordProperty("share_owning_pixel_frame_" + std::to_string(f), std::to_string(share));
    std::printf("frame %d: %.4f of %zu projected points keep their own pixel\n", f, share, projected);
    EXPECT_GT(share, 0.6);
    EXPECT_LE(share, 1.0);
  }
}

}  // namespace
}  // namespace mapserver::dynamics
