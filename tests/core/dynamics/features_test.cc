#include "server/core/dynamics/features.h"

#include <gtest/gtest.h>

#include <chrono>
#include <cmath>
#include <numbers>
#include <random>

#include "readers/kitti_velodyne.h"
#include "tests/testdata/testdata.h"

namespace mapserver::dynamics {
namespace {

PointXYZI P(double x, double y, double z, float intensity = 0.5f) {
  return {static_cast<float>(x), static_cast<float>(y), static_cast<float>(z), intensity};
}

// Points on a plane through `centre` spanned by u and v (a grid, 0.05 m apart).
std::vector<PointXYZI> PlaneAround(const Eigen::Vector3d& centre, const Eigen::Vector3d& u, const Eigen::Vector3d& v) {
  std::vector<PointXYZI> out;
  for (int i = -3; i <= 3; ++i) {
    for (int j = -3; j <= 3; ++j) {
      if (i == 0 && j == 0) continue;
      const Eigen::Vector3d p = centre + 0.05 * i * u + 0.05 * j * v;
      out.push_back(P(p.x(), p.y(), p.z()));
    }
  }
  return out;
}

TEST(NeighbourhoodFeaturesTest, APlaneHasOneNearZeroEigenvalueAndItsNormalFacesTheSensor) {
  const Eigen::Vector3d centre(5, 0, 0);  // a wall x = 5 in front of the sensor
  const auto n = NeighbourhoodFeatures(P(5, 0, 0), PlaneAround(centre, Eigen::Vector3d::UnitY(), Eigen::Vector3d::UnitZ()), 4);
  // Ascending, normalised: f1 ~ 0, f2 + f3 = 1.
  EXPECT_LT(n[0], 1e-6f);
  EXPECT_GT(n[1], 0.2f);
  EXPECT_GT(n[2], 0.2f);
  EXPECT_NEAR(n[0] + n[1] + n[2], 1.f, 1e-5f);
  EXPECT_LE(n[1], n[2]);
  EXPECT_NEAR(n[3], 0.5f, 1e-6f);  // intensity mean
  EXPECT_NEAR(n[4], 0.f, 1e-6f);   // intensity variance
  EXPECT_GT(n[5], 0.05f);          // mean distance
  EXPECT_EQ(n[7], 4.f);            // f8 as given
  EXPECT_NEAR(n[8], 5.f, 1e-5f);   // range
  // Smallest eigenvector = the wall's normal, towards the sensor (-x).
  EXPECT_NEAR(n[9], -1.f, 1e-4f);
  EXPECT_NEAR(n[10], 0.f, 1e-4f);
  EXPECT_NEAR(n[11], 0.f, 1e-4f);
}

TEST(NeighbourhoodFeaturesTest, ALineHasTwoNearZeroEigenvalues) {
  std::vector<PointXYZI> line;
  for (int i = 1; i <= 6; ++i) {
    line.push_back(P(3, 1, 0.1 * i));
    line.push_back(P(3, 1, -0.1 * i));
  }
  const auto n = NeighbourhoodFeatures(P(3, 1, 0), line, 0);
  EXPECT_LT(n[0], 1e-6f);
  EXPECT_LT(n[1], 1e-6f);
  EXPECT_NEAR(n[2], 1.f, 1e-5f);
}

TEST(NeighbourhoodFeaturesTest, DistancesAndIntensitiesFollowEquations4_5To4_8) {
  const std::vector<PointXYZI> nb = {P(1.1, 0, 0, 0.2f), P(1, 0.2, 0, 0.4f), P(1, 0, 0.3, 0.6f)};
  const auto n = NeighbourhoodFeatures(P(1, 0, 0), nb, 0);
  EXPECT_NEAR(n[3], 0.4f, 1e-6f);
  EXPECT_NEAR(n[4], 0.04f, 1e-6f);  // 1 / (m - 1)
  EXPECT_NEAR(n[5], 0.2f, 1e-6f);
  EXPECT_NEAR(n[6], 0.01f, 1e-6f);
}

TEST(NeighbourhoodFeaturesTest, DegenerateNeighbourhoodsGiveZerosExceptCountAndRange) {
  const auto none = NeighbourhoodFeatures(P(3, 4, 0), {}, 7);
  for (int k = 0; k < 12; ++k) {
    if (k == 7 || k == 8) continue;
    EXPECT_EQ(none[static_cast<size_t>(k)], 0.f) << k;
  }
  EXPECT_EQ(none[7], 7.f);
  EXPECT_NEAR(none[8], 5.f, 1e-6f);
  const std::vector<PointXYZI> two = {P(3.1, 4, 0, 0.2f), P(3, 4.1, 0, 0.4f)};
  const auto n2 = NeighbourhoodFeatures(P(3, 4, 0), two, 0);
  EXPECT_EQ(n2[0] + n2[1] + n2[2], 0.f);  // no eigen decomposition below 3 neighbours
  EXPECT_NEAR(n2[3], 0.3f, 1e-6f);        // but the mean and variance are defined
  EXPECT_GT(n2[4], 0.f);
  EXPECT_EQ(n2[9] + n2[10] + n2[11], 0.f);
}

// A hand-made scene in a 16 x 256 image: a wall x = 10 m across the front 90 deg.
RangeImageConfig SmallSensor() {
  RangeImageConfig c;
  c.height = 16;
  c.width = 256;
  c.fov_up_deg = 10;
  c.fov_down_deg = -10;
  return c;
}

std::vector<PointXYZI> Wall(const RangeImageConfig& c) {
  std::vector<PointXYZI> pts;
  for (int row = 0; row < c.height; ++row) {
    const double pitch = (c.fov_up_deg - (row + 0.5) * (c.fov_up_deg - c.fov_down_deg) / c.height) * std::numbers::pi / 180.0;
    for (int col = 96; col < 160; ++col) {
      const double yaw = std::numbers::pi * (1.0 - 2.0 * (col + 0.5) / c.width);
      const Eigen::Vector3d d(std::cos(pitch) * std::cos(yaw), std::cos(pitch) * std::sin(yaw), std::sin(pitch));
      const Eigen::Vector3d p = (10.0 / d.x()) * d;
      pts.push_back(P(p.x(), p.y(), p.z(), 0.3f));
    }
  }
  return pts;
}

TEST(ComputeFeaturesTest, AWallGivesPlanarFeaturesAndEveryPointARow) {
  const RangeImageConfig c = SmallSensor();
  const std::vector<PointXYZI> pts = Wall(c);
  auto image = ProjectToRangeImage(pts, c);
  ASSERT_TRUE(image.ok());
  FeatureOptions o;
  o.radii_m = {0.8, 1.2, 2.0};  // the hand-made wall is sparse: 0.25 m columns, 1.2 m rows
  o.window_half_rows = 2;
  o.window_half_cols = 4;
  auto f = ComputeFeatures(pts, *image, o);
  ASSERT_TRUE(f.ok()) << f.status().ToString();
  EXPECT_EQ(f->rows, 16 * 32);  // one per 2 columns in 64 filled columns of 16 rows
  ASSERT_EQ(f->values.size(), static_cast<size_t>(f->rows) * kNumPointFeatures);
  ASSERT_EQ(f->row_of_point.size(), pts.size());
  for (size_t i = 0; i < pts.size(); ++i) {
    ASSERT_GE(f->row_of_point[i], 0) << i;
    // The row is the point's own pixel or one column beside it in the same image row.
    const int32_t owner = f->point_of_row[static_cast<size_t>(f->row_of_point[i])];
    const int32_t px = image->pixel_of_point[i], opx = image->pixel_of_point[static_cast<size_t>(owner)];
    EXPECT_EQ(px / c.width, opx / c.width);
    EXPECT_LE(std::abs(px % c.width - opx % c.width), 1);
  }
  // A pixel in the middle of the wall: planar at every radius, normal towards the sensor.
  const int32_t mid_pixel = 8 * c.width + 128;
  const int32_t mid_point = image->point_of_pixel[static_cast<size_t>(mid_pixel)];
  ASSERT_GE(mid_point, 0);
  const auto row = f->Row(f->row_of_point[static_cast<size_t>(mid_point)]);
  for (int k = 0; k < 3; ++k) {
    EXPECT_LT(row[static_cast<size_t>(k * kFeaturesPerRadius)], 1e-4f) << "f1 at radius " << k;
    EXPECT_NEAR(row[static_cast<size_t>(k * kFeaturesPerRadius + 3)], 0.3f, 1e-6f);  // intensity
    EXPECT_NEAR(row[static_cast<size_t>(k * kFeaturesPerRadius + 8)], 10.f, 0.6f);   // range
  }
  EXPECT_LT(row[kSmallestEigenvectorOffset], -0.99f);  // normal -x
  EXPECT_LT(row[kPixelNeighbourOffset + 1], 1e-5f);   // g2: the window is planar too
  EXPECT_NEAR(std::abs(row[kPixelNeighbourOffset]), 0.f, 0.05f);  // g1: a vertical plane
}

TEST(ComputeFeaturesTest, RejectsAnImageOfOtherPointsAndBadOptions) {
  const RangeImageConfig c = SmallSensor();
  const std::vector<PointXYZI> pts = Wall(c);
  auto image = ProjectToRangeImage(pts, c);
  ASSERT_TRUE(image.ok());
  const std::vector<PointXYZI> fewer(pts.begin(), pts.begin() + 10);
  auto wrong = ComputeFeatures(fewer, *image, FeatureOptions{});
  ASSERT_FALSE(wrong.ok());
  EXPECT_EQ(wrong.status().code(), StatusCode::kInvalidArgument);
  EXPECT_NE(wrong.status().message().find("pixel_of_point"), std::string::npos);
  FeatureOptions o;
  o.radii_m = {0.5, 0.35, 0.2};
  auto bad = ComputeFeatures(pts, *image, o);
  ASSERT_FALSE(bad.ok());
  EXPECT_NE(bad.status().message().find("radii_m"), std::string::npos);
  o = FeatureOptions{};
  o.sample_step = 0;
  EXPECT_NE(ComputeFeatures(pts, *image, o).status().message().find("sample_step"), std::string::npos);
}

TEST(ComputeFeaturesTest, AppendPerPointValueAddsTheRowPointsValue) {
  const RangeImageConfig c = SmallSensor();
  const std::vector<PointXYZI> pts = Wall(c);
  auto image = ProjectToRangeImage(pts, c);
  ASSERT_TRUE(image.ok());
  auto f = ComputeFeatures(pts, *image, FeatureOptions{});
  ASSERT_TRUE(f.ok());
  std::vector<float> per_point(pts.size());
  for (size_t i = 0; i < per_point.size(); ++i) per_point[i] = static_cast<float>(i);
  const std::vector<float> with = AppendPerPointValue(*f, per_point);
  ASSERT_EQ(with.size(), static_cast<size_t>(f->rows) * kNumPointFeaturesWithMotion);
  for (int r = 0; r < f->rows; r += 37) {
    const size_t base = static_cast<size_t>(r) * kNumPointFeaturesWithMotion;
    EXPECT_EQ(with[base + kNumPointFeatures], static_cast<float>(f->point_of_row[static_cast<size_t>(r)]));
    EXPECT_EQ(with[base + 5], f->Row(r)[5]);
  }
}

TEST(ComputeFeaturesTest, ARealKittiFrameGivesFinite34ValueRowsForEveryProjectedPoint) {
  auto scan = readers::ReadKittiVelodyneBin(testdata::DataPath("kitti00-semantic-mini/velodyne/000000.bin"));
  ASSERT_TRUE(scan.ok()) << scan.status().ToString();
  const auto& pts = scan->points_sensor;
  ASSERT_GT(pts.size(), 100000u);
  auto image = ProjectToRangeImage(pts, RangeImageConfig{});
  ASSERT_TRUE(image.ok());
  const auto t0 = std::chrono::steady_clock::now();
  auto f = ComputeFeatures(pts, *image, FeatureOptions{});
  const double ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
  ASSERT_TRUE(f.ok());
  std::cout << "features of " << pts.size() << " points, " << f->rows << " rows: " << ms << " ms\n";
  EXPECT_GT(f->rows, 40000);
  EXPECT_LT(f->rows, static_cast<int>(pts.size()));
  ASSERT_EQ(f->values.size(), static_cast<size_t>(f->rows) * 34u);
  for (size_t i = 0; i < f->values.size(); ++i) ASSERT_TRUE(std::isfinite(f->values[i])) << i;
  size_t projected = 0, with_row = 0;
  for (size_t i = 0; i < pts.size(); ++i) {
    projected += image->pixel_of_point[i] >= 0;
    with_row += f->row_of_point[i] >= 0;
  }
  EXPECT_EQ(with_row, projected);
  // Layout: f9 (range) of the three radii agree; eigenvalues normalised; most rows have neighbours.
  size_t with_eigen = 0;
  for (int r = 0; r < f->rows; ++r) {
    const auto row = f->Row(r);
    ASSERT_EQ(row[8], row[17]);
    ASSERT_EQ(row[8], row[26]);
    ASSERT_GT(row[8], 0.f);
    const float s = row[0] + row[1] + row[2];
    if (s > 0.f) {
      ++with_eigen;
      ASSERT_NEAR(s, 1.f, 1e-4f);
      ASSERT_LE(row[0], row[1] + 1e-6f);
      ASSERT_LE(row[1], row[2] + 1e-6f);
    }
    // The radius neighbourhoods are nested: f8 (window points outside) shrinks with the radius.
    ASSERT_GE(row[7], row[16]);
    ASSERT_GE(row[16], row[25]);
  }
  EXPECT_GT(with_eigen, static_cast<size_t>(f->rows) / 2);
}

}  // namespace
}  // namespace mapserver::dynamics
