// Scan-to-map localization (server/core/registration/map_localizer.h) on SYNTHETIC towns with
// known poses: tracking from an offset prediction, the tests a registration must pass, the
// global search with no prior and within an area, its ambiguity in a town that repeats itself,
// the target read around the robot only, and the scan's movable points left out.
#include <gtest/gtest.h>

#include <cmath>
#include <memory>
#include <random>
#include <vector>

#include "server/core/registration/map_localizer.h"

namespace mapserver::registration {
namespace {

// SYNTHETIC: ground over [-extent, extent]^2 and box buildings (walls only, 3..9 m high) at
// random places (fixed seed), sampled every `step_m`. With `repeat_m` > 0, the buildings repeat
// along x every repeat_m (a town that looks the same every block).
std::vector<Eigen::Vector3d> SyntheticTown(double extent_m, double step_m, unsigned seed, double repeat_m = 0.0) {
  std::vector<Eigen::Vector3d> points;
  for (double x = -extent_m; x <= extent_m; x += step_m) {
    for (double y = -extent_m; y <= extent_m; y += step_m) points.emplace_back(x, y, 0.0);
  }
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> place(-extent_m, extent_m), size(3.0, 12.0), height(3.0, 9.0);
  struct Box { double x, y, w, d, h; };
  std::vector<Box> boxes;
  for (int i = 0; i < 40; ++i) boxes.push_back({place(rng), place(rng), size(rng), size(rng), height(rng)});
  if (repeat_m > 0.0) {
    std::vector<Box> repeated;
    for (const Box& b : boxes) {
      if (b.x < -extent_m + repeat_m) {
        for (double x = b.x; x <= extent_m; x += repeat_m) repeated.push_back({x, b.y, b.w, b.d, b.h});
      }
    }
    boxes = repeated;
  }
  for (const Box& b : boxes) {
    for (double z = 0.0; z <= b.h; z += step_m) {
      for (double t = 0.0; t <= b.w; t += step_m) {
        points.emplace_back(b.x + t, b.y, z);
        points.emplace_back(b.x + t, b.y + b.d, z);
      }
      for (double t = 0.0; t <= b.d; t += step_m) {
        points.emplace_back(b.x, b.y + t, z);
        points.emplace_back(b.x + b.w, b.y + t, z);
      }
    }
  }
  return points;
}

// A view of fixed points that counts its reads.
class PointsView : public StaticMapView {
 public:
  explicit PointsView(std::vector<Eigen::Vector3d> points) : points_(std::move(points)) {
    for (const Eigen::Vector3d& p : points_) bounds_.extend(p);
  }
  std::vector<Eigen::Vector3d> StaticPoints(const Eigen::AlignedBox3d& box_map) const override {
    ++reads;
    last_read = box_map;
    std::vector<Eigen::Vector3d> out;
    for (const Eigen::Vector3d& p : points_) {
      if (box_map.contains(p)) out.push_back(p);
    }
    return out;
  }
  std::optional<Eigen::AlignedBox3d> Bounds() const override {
    if (points_.empty()) return std::nullopt;
    return bounds_;
  }
  uint64_t version() const override { return version_; }
  // The map changed: it holds `points` now.
  void Replace(std::vector<Eigen::Vector3d> points) {
    points_ = std::move(points);
    bounds_ = Eigen::AlignedBox3d();
    for (const Eigen::Vector3d& p : points_) bounds_.extend(p);
    ++version_;
  }
  mutable int reads = 0;
  mutable Eigen::AlignedBox3d last_read;

 private:
  uint64_t version_ = 1;
  std::vector<Eigen::Vector3d> points_;
  Eigen::AlignedBox3d bounds_;
};

Transform3d Pose(double x, double y, double z, double yaw_deg) {
  Transform3d T = Transform3d::Identity();
  T.linear() = Eigen::AngleAxisd(yaw_deg * M_PI / 180, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  T.translation() = Eigen::Vector3d(x, y, z);
  return T;
}

// What a sensor at T_map_sensor sees of `scene`: the points within `range_m` (no occlusion),
// every third one, with 2 cm of noise, in the sensor frame.
std::vector<PointXYZI> ScanOf(const std::vector<Eigen::Vector3d>& scene, const Transform3d& T_map_sensor,
                              double range_m = 50.0, unsigned seed = 7) {
  std::mt19937 rng(seed);
  std::normal_distribution<double> noise(0.0, 0.02);
  const Transform3d T_sensor_map = T_map_sensor.inverse();
  std::vector<PointXYZI> out;
  for (size_t i = 0; i < scene.size(); i += 3) {
    const Eigen::Vector3d p = T_sensor_map * scene[i];
    if (p.norm() > range_m) continue;
    out.push_back({static_cast<float>(p.x() + noise(rng)), static_cast<float>(p.y() + noise(rng)),
                   static_cast<float>(p.z() + noise(rng)), 0.5f});
  }
  return out;
}


MapLocalizerOptions TestOptions() {
  MapLocalizerOptions o;
  o.max_range_m = 50.0;
  o.min_target_points = 500;
  return o;
}

TEST(MapLocalizerTest, TrackRecoversAnOffsetPrediction) {
  const std::vector<Eigen::Vector3d> town = SyntheticTown(80, 0.25, 1);
  MapLocalizer localizer(std::make_shared<PointsView>(town), TestOptions());
  const Transform3d truth = Pose(3, -4, 1.8, 30);
  const std::vector<PointXYZI> scan = ScanOf(town, truth);
  const Transform3d prediction = truth * Pose(1.2, -0.8, 0.1, 4);
  auto tracked = localizer.Track(scan, {}, prediction);
  ASSERT_TRUE(tracked.ok()) << tracked.status().ToString();
  EXPECT_LT((tracked->T_map_sensor.translation() - truth.translation()).norm(), 0.05);
  EXPECT_LT(YawDifferenceDeg(tracked->T_map_sensor, truth), 0.2);
  EXPECT_GT(tracked->structure_inlier_fraction, 0.9);
  // The covariance is a covariance: symmetric, positive, small for a well-constrained fit.
  EXPECT_TRUE(tracked->icp.covariance.isApprox(tracked->icp.covariance.transpose(), 1e-9));
  EXPECT_GT(tracked->icp.covariance(0, 0), 0.0);
  EXPECT_LT(tracked->icp.covariance(0, 0), 0.01);
}

TEST(MapLocalizerTest, TrackRefusesWhatDoesNotHold) {
  const std::vector<Eigen::Vector3d> town = SyntheticTown(80, 0.25, 1);
  const Transform3d truth = Pose(3, -4, 1.8, 30);
  {
    // A scan of another town does not fit this one.
    MapLocalizer localizer(std::make_shared<PointsView>(town), TestOptions());
    const std::vector<Eigen::Vector3d> other = SyntheticTown(80, 0.25, 99);
    auto tracked = localizer.Track(ScanOf(other, truth), {}, truth);
    ASSERT_FALSE(tracked.ok());
    EXPECT_EQ(tracked.status().code(), StatusCode::kFailedPrecondition) << tracked.status().ToString();
  }
  {
    // A correction larger than allowed is refused even where the fit is good.
    MapLocalizerOptions o = TestOptions();
    o.max_correction_m = 0.5;
    MapLocalizer localizer(std::make_shared<PointsView>(town), o);
    auto tracked = localizer.Track(ScanOf(town, truth), {}, truth * Pose(1.2, 0, 0, 0));
    ASSERT_FALSE(tracked.ok());
    EXPECT_NE(tracked.status().message().find("moved the prediction"), std::string::npos)
        << tracked.status().ToString();
  }
  {
    // Off the map: NOT_FOUND, the map does not cover the scan.
    MapLocalizer localizer(std::make_shared<PointsView>(town), TestOptions());
    auto tracked = localizer.Track(ScanOf(town, truth), {}, Pose(1000, 0, 1.8, 0));
    ASSERT_FALSE(tracked.ok());
    EXPECT_EQ(tracked.status().code(), StatusCode::kNotFound) << tracked.status().ToString();
  }
  {
    MapLocalizer localizer(std::make_shared<PointsView>(town), TestOptions());
    auto tracked = localizer.Track({{0.1f, 0.f, 0.f, 0.f}}, {}, truth);
    ASSERT_FALSE(tracked.ok());
    EXPECT_EQ(tracked.status().code(), StatusCode::kInvalidArgument);
  }
}

TEST(MapLocalizerTest, TargetIsReadAroundTheRobotAndAgainOnlyAfterItMoved) {
  const std::vector<Eigen::Vector3d> town = SyntheticTown(150, 0.5, 1);
  auto view = std::make_shared<PointsView>(town);
  MapLocalizerOptions o = TestOptions();
  MapLocalizer localizer(view, o);
  for (int i = 0; i < 12; ++i) {
    const Transform3d truth = Pose(-20 + 2.0 * i, 0, 1.8, 0);
    auto tracked = localizer.Track(ScanOf(town, truth), {}, truth * Pose(0.3, 0.2, 0, 1));
    ASSERT_TRUE(tracked.ok()) << i << ": " << tracked.status().ToString();
    EXPECT_LT((tracked->T_map_sensor.translation() - truth.translation()).norm(), 0.1) << i;
  }
  // 22 m driven, refreshed once the robot is refresh_distance_m (20 m) from the first read's
  // centre; each read only reaches max_range_m + target_margin_m around the robot.
  EXPECT_EQ(view->reads, 2);
  EXPECT_NEAR(view->last_read.sizes().x(), 2 * (o.max_range_m + o.target_margin_m), 1e-9);
}

TEST(MapLocalizerTest, TargetIsReadAgainWhileTheMapFillsAndAfterItChanged) {
  const std::vector<Eigen::Vector3d> town = SyntheticTown(80, 0.5, 1);
  auto view = std::make_shared<PointsView>(std::vector<Eigen::Vector3d>{});
  MapLocalizerOptions o = TestOptions();
  MapLocalizer localizer(view, o);
  const Transform3d truth = Pose(3, -4, 1.8, 30);
  const std::vector<PointXYZI> scan = ScanOf(town, truth);
  // Nothing in the map yet; an unchanged map is not read again.
  EXPECT_EQ(localizer.Track(scan, {}, truth).status().code(), StatusCode::kNotFound);
  EXPECT_EQ(localizer.Track(scan, {}, truth).status().code(), StatusCode::kNotFound);
  EXPECT_EQ(view->reads, 1);
  // The map got its first scans: the next frame reads it at once.
  view->Replace(town);
  ASSERT_TRUE(localizer.Track(scan, {}, truth).ok());
  EXPECT_EQ(view->reads, 2);
  // A changed map is read again after refresh_frames frames on the last read, not before.
  view->Replace(town);
  for (int i = 0; i < o.refresh_frames; ++i) ASSERT_TRUE(localizer.Track(scan, {}, truth).ok());
  EXPECT_EQ(view->reads, 2);
  ASSERT_TRUE(localizer.Track(scan, {}, truth).ok());
  EXPECT_EQ(view->reads, 3);
}

TEST(MapLocalizerTest, MovablePointsOfTheScanAreLeftOut) {
  const std::vector<Eigen::Vector3d> town = SyntheticTown(80, 0.25, 1);
  const Transform3d truth = Pose(3, -4, 1.8, 30);
  std::vector<PointXYZI> scan = ScanOf(town, truth);
  // A wall of clutter 5 m ahead that the map does not hold, labelled movable.
  DynamicProbabilitiesPerPoint probabilities(scan.size());
  for (double y = -6; y <= 6; y += 0.1) {
    for (double z = -1.5; z <= 2; z += 0.1) {
      scan.push_back({5.f, static_cast<float>(y), static_cast<float>(z), 0.5f});
      probabilities.push_back({0.1f, 0.8f, 0.1f});
    }
  }
  MapLocalizer localizer(std::make_shared<PointsView>(town), TestOptions());
  auto labelled = localizer.Track(scan, probabilities, truth);
  ASSERT_TRUE(labelled.ok()) << labelled.status().ToString();
  auto unlabelled = localizer.Track(scan, {}, truth);
  ASSERT_TRUE(unlabelled.ok()) << unlabelled.status().ToString();
  EXPECT_LT(labelled->registration_points, unlabelled->registration_points);
  EXPECT_GT(labelled->structure_inlier_fraction, unlabelled->structure_inlier_fraction);
}

TEST(MapLocalizerTest, GlobalSearchFindsTheScanWithNoPrior) {
  const std::vector<Eigen::Vector3d> town = SyntheticTown(80, 0.25, 1);
  MapLocalizer localizer(std::make_shared<PointsView>(town), TestOptions());
  for (const Transform3d& truth : {Pose(3, -4, 1.8, 30), Pose(-41, 22, 1.8, -120), Pose(35, 37, 1.8, 181)}) {
    auto found = localizer.Search(ScanOf(town, truth), {}, Eigen::Matrix3d::Identity(), std::nullopt);
    ASSERT_TRUE(found.ok()) << found.status().ToString();
    ASSERT_FALSE(found->ranked.empty());
    const MapRegistration& best = found->ranked[0];
    EXPECT_LT((best.T_map_sensor.translation() - truth.translation()).norm(), 0.1)
        << best.T_map_sensor.translation().transpose();
    EXPECT_LT(YawDifferenceDeg(best.T_map_sensor, truth), 0.3);
    EXPECT_LT(found->ambiguity, 0.8);
    EXPECT_GT(found->poses_scored, 10000u);
  }
}

TEST(MapLocalizerTest, GlobalSearchWithinAnAreaAndInAMapThatRepeatsItself) {
  const Transform3d truth = Pose(10, 3, 1.8, 80);
  {
    const std::vector<Eigen::Vector3d> town = SyntheticTown(80, 0.25, 1);
    MapLocalizer localizer(std::make_shared<PointsView>(town), TestOptions());
    // An area around a GNSS fix 5 m off.
    const Eigen::AlignedBox2d area(Eigen::Vector2d(-5, -12), Eigen::Vector2d(25, 18));
    auto found = localizer.Search(ScanOf(town, truth), {}, Eigen::Matrix3d::Identity(), area);
    ASSERT_TRUE(found.ok()) << found.status().ToString();
    EXPECT_LT((found->ranked[0].T_map_sensor.translation() - truth.translation()).norm(), 0.1);
    // An area the robot is not in: whatever is found fits badly.
    const Eigen::AlignedBox2d elsewhere(Eigen::Vector2d(-70, -70), Eigen::Vector2d(-50, -50));
    auto wrong = localizer.Search(ScanOf(town, truth), {}, Eigen::Matrix3d::Identity(), elsewhere);
    if (wrong.ok()) {
      EXPECT_LT(wrong->ranked[0].structure_inlier_fraction, 0.6);
    }
  }
  {
    // Every 40 m the same: the scan fits two places alike, which the ambiguity says.
    const std::vector<Eigen::Vector3d> town = SyntheticTown(80, 0.25, 3, 40.0);
    MapLocalizer localizer(std::make_shared<PointsView>(town), TestOptions());
    auto found = localizer.Search(ScanOf(town, truth, 15.0), {}, Eigen::Matrix3d::Identity(), std::nullopt);
    ASSERT_TRUE(found.ok()) << found.status().ToString();
    ASSERT_GE(found->ranked.size(), 2u);
    EXPECT_GT(found->ambiguity, 0.9);
  }
}

TEST(MapLocalizerTest, AnAreaLargerThanAllowedIsNotSearched) {
  const std::vector<Eigen::Vector3d> town = SyntheticTown(80, 0.5, 1);
  MapLocalizerOptions o = TestOptions();
  o.max_search_area_m2 = 50.0 * 50.0;  // the town is 160 m square
  MapLocalizer localizer(std::make_shared<PointsView>(town), o);
  const Transform3d truth = Pose(3, -4, 1.8, 30);
  auto whole = localizer.Search(ScanOf(town, truth), {}, Eigen::Matrix3d::Identity(), std::nullopt);
  ASSERT_FALSE(whole.ok());
  EXPECT_EQ(whole.status().code(), StatusCode::kNotFound);
  EXPECT_NE(whole.status().message().find("GNSS fix"), std::string::npos) << whole.status().ToString();
  const Eigen::AlignedBox2d around(Eigen::Vector2d(-15, -20), Eigen::Vector2d(20, 10));
  auto near = localizer.Search(ScanOf(town, truth), {}, Eigen::Matrix3d::Identity(), around);
  ASSERT_TRUE(near.ok()) << near.status().ToString();
  EXPECT_LT((near->ranked[0].T_map_sensor.translation() - truth.translation()).norm(), 0.1);
}

TEST(MapLocalizerTest, SearchOnAnEmptyMapIsNotFound) {
  MapLocalizer localizer(std::make_shared<PointsView>(std::vector<Eigen::Vector3d>{}), TestOptions());
  auto found = localizer.Search(ScanOf(SyntheticTown(80, 0.5, 1), Pose(0, 0, 1.8, 0)), {}, Eigen::Matrix3d::Identity(),
                                std::nullopt);
  ASSERT_FALSE(found.ok());
  EXPECT_EQ(found.status().code(), StatusCode::kNotFound);
}

}  // namespace
}  // namespace mapserver::registration
