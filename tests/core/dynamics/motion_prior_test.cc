#include "server/core/dynamics/motion_prior.h"

#include <gtest/gtest.h>

#include <cmath>
#include <numbers>

#include "readers/labelled_scans.h"
#include "tests/testdata/testdata.h"

namespace mapserver::dynamics {
namespace {

// A hand-made scene seen by a 16 x 256 sensor (+10 .. -10 deg): a wall x = 20 m across the front
// 90 deg, optionally a box face at x = box_x_m spanning |y| < 1 m, |z| < 1 m.
std::vector<PointXYZI> Scene(double sensor_x_m, double box_x_m) {
  std::vector<PointXYZI> pts;
  for (int row = 0; row < 16; ++row) {
    const double pitch = (10.0 - (row + 0.5) * 20.0 / 16) * std::numbers::pi / 180.0;
    for (int col = 96; col < 160; ++col) {
      const double yaw = std::numbers::pi * (1.0 - 2.0 * (col + 0.5) / 256);
      const Eigen::Vector3d d(std::cos(pitch) * std::cos(yaw), std::cos(pitch) * std::sin(yaw), std::sin(pitch));
      double t = (20.0 - sensor_x_m) / d.x();
      if (box_x_m > 0) {
        const double tb = (box_x_m - sensor_x_m) / d.x();
        const Eigen::Vector3d hit = tb * d;
        if (std::abs(hit.y()) < 1.0 && std::abs(hit.z()) < 1.0) t = tb;
      }
      const Eigen::Vector3d p = t * d;
      pts.push_back({static_cast<float>(p.x()), static_cast<float>(p.y()), static_cast<float>(p.z()), 0.3f});
    }
  }
  return pts;
}

RangeImageConfig SmallSensor() {
  RangeImageConfig c;
  c.height = 16;
  c.width = 256;
  c.fov_up_deg = 10;
  c.fov_down_deg = -10;
  return c;
}

DynamicsFrame FrameAt(const std::vector<PointXYZI>& pts, double sensor_x_m, double t_s) {
  DynamicsFrame f;
  f.points_sensor = pts;
  f.T_map_sensor = Transform3d::Identity();
  f.T_map_sensor.translation() = Eigen::Vector3d(sensor_x_m, 0, 0);
  f.timestamp_s = t_s;
  return f;
}

TEST(MotionPriorTest, AnObjectWhereTheWallWasSeenIsMovingTheWallIsNot) {
  const RangeImageConfig c = SmallSensor();
  MotionPrior prior(MotionPriorOptions{}, c);
  // First frame: the wall only (the sensor at x = 0); second: the sensor moved 1 m, a box
  // appeared at x = 10 m in front of the wall.
  const std::vector<PointXYZI> a = Scene(0.0, -1), b = Scene(1.0, 10.0);
  auto img_a = ProjectToRangeImage(a, c);
  ASSERT_TRUE(img_a.ok());
  const std::vector<float> first = prior.ScorePixels(FrameAt(a, 0.0, 0.0), *img_a);
  for (float s : first) EXPECT_EQ(s, 0.f);  // nothing to compare with yet
  EXPECT_EQ(prior.references(), 2u);         // previous scan (also the first keyframe)

  auto img_b = ProjectToRangeImage(b, c);
  ASSERT_TRUE(img_b.ok());
  const std::vector<float> per_px = prior.ScorePixels(FrameAt(b, 1.0, 0.1), *img_b);
  const std::vector<float> per_point = MotionPrior::PerPoint(*img_b, per_px);
  int box_hi = 0, box_n = 0, wall_hi = 0, wall_n = 0;
  for (size_t i = 0; i < b.size(); ++i) {
    const bool on_box = std::abs(b[i].x - 9.0f) < 0.01f;  // sensor frame: box at 10 - 1 m
    if (on_box) {
      ++box_n;
      box_hi += per_point[i] > 0.9f;
    } else {
      ++wall_n;
      wall_hi += per_point[i] > 0.1f;
    }
  }
  ASSERT_GT(box_n, 20);
  // Box points away from its border see the wall 10 m behind them in the first scan.
  EXPECT_GT(box_hi, box_n / 2);
  EXPECT_EQ(wall_hi, 0);
}

TEST(MotionPriorTest, StaticSceneUnderEgoMotionGivesNoEvidenceAndNoPoseResets) {
  const RangeImageConfig c = SmallSensor();
  MotionPrior prior(MotionPriorOptions{}, c);
  for (int k = 0; k < 6; ++k) {
    const double x = 0.8 * k;
    const std::vector<PointXYZI> pts = Scene(x, 12.0);  // the box stands still at x = 12 m
    auto img = ProjectToRangeImage(pts, c);
    ASSERT_TRUE(img.ok());
    const std::vector<float> s = prior.ScorePixels(FrameAt(pts, x, 0.1 * k), *img);
    for (float v : s) ASSERT_EQ(v, 0.f) << "frame " << k;
  }
  EXPECT_GE(prior.references(), 2u);
  const std::vector<PointXYZI> pts = Scene(0.0, -1);
  auto img = ProjectToRangeImage(pts, c);
  DynamicsFrame no_pose = FrameAt(pts, 0.0, 1.0);
  no_pose.has_pose = false;
  (void)prior.ScorePixels(no_pose, *img);
  EXPECT_EQ(prior.references(), 0u);
}

TEST(MotionPriorTest, RejectsBadOptions) {
  MotionPriorOptions o;
  EXPECT_TRUE(o.Validate().ok());
  o.full_score_m = 0;
  const Status s = o.Validate();
  ASSERT_FALSE(s.ok());
  EXPECT_NE(s.message().find("full_score_m"), std::string::npos);
}

// Real KITTI tracking scans with OXTS poses: points of the moving tracks get far more motion
// evidence than static points.
TEST(MotionPriorTest, RealTrackingScansSeparateMovingFromStatic) {
  readers::KittiLoadOptions o;
  o.first_scan = 20;
  o.num_scans = 12;
  o.remove_ground = false;
  auto scans = readers::LoadKittiTracking(testdata::DataPath("kitti-tracking-0000"), o);
  ASSERT_TRUE(scans.ok()) << scans.status().message();
  const RangeImageConfig c;
  MotionPrior prior(MotionPriorOptions{}, c);
  double sum_moving = 0, sum_static = 0;
  size_t n_moving = 0, n_static = 0, static_high = 0;
  for (size_t k = 0; k < scans->size(); ++k) {
    const readers::LabelledScan& s = (*scans)[k];
    auto img = ProjectToRangeImage(s.points_sensor, c);
    ASSERT_TRUE(img.ok());
    DynamicsFrame f;
    f.points_sensor = s.points_sensor;
    f.T_map_sensor = s.T_map_sensor;
    f.timestamp_s = s.timestamp_s;
    const std::vector<float> score = MotionPrior::PerPoint(*img, prior.ScorePixels(f, *img));
    if (k < 6) continue;  // let the keyframes fill
    for (size_t i = 0; i < score.size(); ++i) {
      if (!s.labelled[i]) continue;
      if (s.truth[i] == DynamicType::kMoving) {
        sum_moving += static_cast<double>(score[i]);
        ++n_moving;
      } else if (s.truth[i] == DynamicType::kStatic) {
        sum_static += static_cast<double>(score[i]);
        ++n_static;
        static_high += score[i] > 0.5f;
      }
    }
  }
  ASSERT_GT(n_moving, 500u);
  const double mean_moving = sum_moving / static_cast<double>(n_moving);
  const double mean_static = sum_static / static_cast<double>(n_static);
  RecordProperty("mean_score_moving", std::to_string(mean_moving));
  RecordProperty("mean_score_static", std::to_string(mean_static));
  std::printf("motion prior: mean score moving %.3f static %.4f, static > 0.5: %.4f\n", mean_moving, mean_static,
              static_cast<double>(static_high) / static_cast<double>(n_static));
  EXPECT_GT(mean_moving, 8.0 * mean_static);
  EXPECT_LT(static_cast<double>(static_high) / static_cast<double>(n_static), 0.03);
}

}  // namespace
}  // namespace mapserver::dynamics
