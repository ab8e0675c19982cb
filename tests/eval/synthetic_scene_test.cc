#include "tests/eval/synthetic_scene.h"

#include <gtest/gtest.h>

#include <cmath>

#include "tests/eval/actuality.h"
#include "readers/kitti_odometry.h"
#include "readers/kitti_velodyne.h"
#include "tests/eval/synthetic_export.h"
#include "tests/testdata/testdata.h"

#include <cstdio>
#include <fstream>

namespace mapserver::eval {
namespace {

TEST(SyntheticStreetTest, RaysHitFacadesAndGroundAtTheRightDistance) {
  const SyntheticStreet street;
  const Eigen::Vector3d o = street.SensorPose(kSensorStopsScan).translation();
  EXPECT_DOUBLE_EQ(o.x(), 12.0);
  EXPECT_NEAR(o.z(), kGroundZ + 1.73, 1e-12);
  const auto left = street.CastRay(30, o, Eigen::Vector3d::UnitY());
  ASSERT_TRUE(left.has_value());
  EXPECT_NEAR(left->range_m, 7.1, 1e-9);
  EXPECT_EQ(left->object, kFacadeLeftObject);
  EXPECT_EQ(left->type, DynamicType::kStatic);
  const Eigen::Vector3d up_left = Eigen::Vector3d(0, 1, 1).normalized();  // 45 degrees up
  const auto high = street.CastRay(30, o, up_left);
  ASSERT_TRUE(high.has_value());
  EXPECT_NEAR(high->range_m, 7.1 * std::sqrt(2.0), 1e-9);
  const auto right = street.CastRay(30, o, -Eigen::Vector3d::UnitY());
  ASSERT_TRUE(right.has_value());
  EXPECT_NEAR(right->range_m, 7.1, 1e-9);
  EXPECT_EQ(right->object, kFacadeRightObject);
  const auto down = street.CastRay(30, o, -Eigen::Vector3d::UnitZ());
  ASSERT_TRUE(down.has_value());
  EXPECT_NEAR(down->range_m, 1.73, 1e-9);
  EXPECT_EQ(down->object, kGroundObject);
  // Along the street nothing is within 80 m at the height of the sensor.
  EXPECT_FALSE(street.CastRay(30, o, Eigen::Vector3d::UnitX()).has_value());
}

TEST(SyntheticStreetTest, ObjectsHaveTheirTypeAtEachScan) {
  const SyntheticStreet street;
  const auto ray_to = [&](int scan, const Eigen::Vector3d& target) {
    const Eigen::Vector3d o = street.SensorPose(scan).translation();
    return street.CastRay(scan, o, (target - o).normalized());
  };
  // Car B is parked (movable) until it leaves at scan 40; then its place is empty.
  const Eigen::Vector3d car_b_side(18.1, -3.7 - 1e-3, 0.9);
  for (int scan : {1, 30, 39}) {
    const auto hit = ray_to(scan, car_b_side);
    ASSERT_TRUE(hit.has_value()) << scan;
    EXPECT_EQ(hit->object, kCarLeavingObject) << scan;
    EXPECT_EQ(hit->type, DynamicType::kMovable) << scan;
  }
  // From scan 40 on its parking place is empty (the box has moved on by more than its length).
  EXPECT_FALSE(street.CarBox(kCarLeavingObject, kCarLeavesScan)
                   ->intersects(*street.CarBox(kCarLeavingObject, kCarLeavesScan - 1)));
  const auto after = ray_to(kCarLeavesScan + 3, car_b_side);
  ASSERT_TRUE(after.has_value());
  EXPECT_NE(after->object, kCarLeavingObject);
  EXPECT_EQ(after->type, DynamicType::kStatic);
  EXPECT_EQ(street.TypeOf(kCarLeavingObject, kCarLeavesScan), DynamicType::kMoving);
  // Car A moves while arriving and is movable once parked.
  EXPECT_EQ(street.TypeOf(kCarArrivingObject, kCarParksScan - 1), DynamicType::kMoving);
  const auto parked = ray_to(kCarParksScan + 5, Eigen::Vector3d(24.1, 3.7 + 1e-3, 0.9));
  ASSERT_TRUE(parked.has_value());
  EXPECT_EQ(parked->object, kCarArrivingObject);
  EXPECT_EQ(parked->type, DynamicType::kMovable);
  EXPECT_FALSE(street.CarBox(kCarArrivingObject, kCarArrivesScan - 1).has_value());
  // Pedestrians move only while crossing.
  EXPECT_EQ(street.TypeOf(kPedestrian1Object, kPedestriansStartScan - 1), DynamicType::kMovable);
  EXPECT_EQ(street.TypeOf(kPedestrian1Object, 37), DynamicType::kMoving);
  EXPECT_EQ(street.TypeOf(kPedestrian2Object, kPedestriansEndScan + 1), DynamicType::kMovable);
  EXPECT_NEAR(street.PedestrianXY(kPedestrian1Object, kPedestriansEndScan).y(), 6.0, 1e-12);
}

TEST(SyntheticStreetTest, ScanLabelsEachPointByTheObjectItHit) {
  const SyntheticStreet street;
  const LabelledScan s = street.MakeScan(30);
  ASSERT_GT(s.points_sensor.size(), 30000u);
  ASSERT_EQ(s.truth.size(), s.points_sensor.size());
  ASSERT_EQ(s.object.size(), s.points_sensor.size());
  size_t car_b = 0, ped = 0;
  for (size_t i = 0; i < s.points_sensor.size(); ++i) {
    const PointXYZI& p = s.points_sensor[i];
    const double range = Eigen::Vector3d(p.x, p.y, p.z).norm();
    EXPECT_LE(range, 80.0);
    if (s.object[i] == kCarLeavingObject) {
      ++car_b;
      EXPECT_EQ(s.truth[i], DynamicType::kMovable);
    }
    if (s.object[i] == kPedestrian1Object || s.object[i] == kPedestrian2Object) {
      ++ped;
      EXPECT_EQ(s.truth[i], DynamicType::kMoving);
    }
    if (s.object[i] <= kFacadeRightObject) {
      EXPECT_EQ(s.truth[i], DynamicType::kStatic);
    }
  }
  EXPECT_GT(car_b, 200u);
  EXPECT_GT(ped, 10u);
}

// The probabilistic map follows the car that leaves: its cells break within 3 scans of scan 40
// and end free; the all-data map would keep them occupied much longer.
TEST(SyntheticStreetTest, ProbabilisticMapDetectsTheCarThatLeft) {
  SyntheticSceneOptions so;
  so.num_scans = 46;
  so.sensor.beams = 32;
  so.sensor.azimuth_steps = 256;
  so.sensor.max_range_m = 40.0;  // shorter rays: the car is 6 to 8 m from the sensor
  const SyntheticStreet street(so);
  std::vector<LabelledScan> scans = street.MakeSequence();
  auto source = std::move(*MakeDynamicsSource(kNoisyLabelsName, {}));
  ApplySource(*source, scans);
  ActualityOptions o;
  o.p0 = 0.5f;
  o.gt_radius_m = 20.0;
  o.static_evaluations = false;
  o.map.max_range_m = 40.0;
  o.tracked = {{"car_b_left_at_40", kCarLeavingObject, 1, kCarLeavesScan - 1, kCarLeavesScan, true}};
  StatusOr<ActualityResult> r = RunActuality(scans, o);
  ASSERT_TRUE(r.ok()) << r.status().ToString();
  const TrackedGroupResult* prob = nullptr;
  for (const TrackedGroupResult& g : r->tracked) {
    if (g.method == "probabilistic") prob = &g;
  }
  ASSERT_NE(prob, nullptr);
  size_t evaluated = 0, detected = 0, free_at_end = 0, agree = 0;
  for (const TrackedCellResult& c : prob->cells) {
    agree += c.shadow_matches_map;
    if (!c.occupied_before) continue;
    ++evaluated;
    bool in_time = false;
    for (uint32_t d : c.detections) in_time = in_time || (d >= 40u && d <= 43u);
    detected += in_time;
    free_at_end += c.final_reflectance < 0.5f;
  }
  ASSERT_GT(evaluated, 50u);
  EXPECT_EQ(agree, prob->cells.size());  // the break tracking follows the map's own cells
  EXPECT_GE(static_cast<double>(detected) / evaluated, 0.95);
  EXPECT_GE(static_cast<double>(free_at_end) / evaluated, 0.95);
  // The map of all data still holds parts of the car six scans later.
  const auto& all_free = r->json["actuality"]["methods"]["all_data"]["free"];
  const auto& prob_free = r->json["actuality"]["methods"]["probabilistic"]["free"];
  EXPECT_GT(prob_free.back().get<double>(), all_free.back().get<double>());
}

}  // namespace
}  // namespace mapserver::eval

namespace mapserver::eval {
namespace {

TEST(SyntheticExportTest, TheKittiOdometryFolderReadsBackAsTheSameScansAndPoses) {
  const testdata::TempDir dir;
  SyntheticSceneOptions options;
  options.num_scans = 3;
  options.sensor.beams = 16;
  options.sensor.azimuth_steps = 256;
  const SyntheticStreet street(options);
  ASSERT_TRUE(WriteSyntheticStreetAsKittiOdometry(street, dir.path()).ok());
  auto poses = readers::ReadKittiOdometryPoses(dir.File("poses.txt"));
  ASSERT_TRUE(poses.ok()) << poses.status().ToString();
  ASSERT_EQ(poses->size(), 3u);
  auto calib = readers::ReadKittiOdometryCalib(dir.File("calib.txt"));
  ASSERT_TRUE(calib.ok()) << calib.status().ToString();
  EXPECT_TRUE(calib->T_cam0_velo.isApprox(Transform3d::Identity()));
  for (int scan = 1; scan <= 3; ++scan) {
    EXPECT_LT(((*poses)[static_cast<size_t>(scan - 1)].matrix() - street.SensorPose(scan).matrix()).norm(), 1e-6);
    char name[32];
    std::snprintf(name, sizeof(name), "velodyne/%06d.bin", scan - 1);
    auto read = readers::ReadKittiVelodyneBin(dir.File(name));
    ASSERT_TRUE(read.ok()) << read.status().ToString();
    const LabelledScan expected = street.MakeScan(scan);
    ASSERT_EQ(read->points_sensor.size(), expected.points_sensor.size());
    ASSERT_GT(read->points_sensor.size(), 100u);
    EXPECT_EQ(read->points_sensor[7].x, expected.points_sensor[7].x);
    EXPECT_EQ(read->points_sensor.back().z, expected.points_sensor.back().z);
  }
  std::ifstream readme(dir.File("README.txt"));
  std::string first_word;
  readme >> first_word;
  EXPECT_EQ(first_word, "SYNTHETIC");
}

}  // namespace
}  // namespace mapserver::eval
