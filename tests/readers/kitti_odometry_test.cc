// KITTI odometry seq 00 frames 0-5 (kitti00-semantic-mini): scans, SemanticKITTI labels, poses.
#include <gtest/gtest.h>

#include <array>
#include <cmath>
#include <map>

#include "readers/kitti_odometry.h"
#include "readers/kitti_velodyne.h"
#include "readers/semantic_kitti.h"
#include "tests/readers/readers_test_util.h"
#include "tests/testdata/testdata.h"

namespace mapserver::readers {
namespace {

using testdata::DataPath;

std::string VelodynePath(int frame) {
  return DataPath("kitti00-semantic-mini/velodyne/00000" + std::to_string(frame) + ".bin");
}
std::string LabelPath(int frame) {
  return DataPath("kitti00-semantic-mini/labels/00000" + std::to_string(frame) + ".label");
}

TEST(KittiVelodyneTest, FramesHaveTheReadmePointCounts) {
  const std::array<size_t, 6> expected = {124668, 124605, 124478, 124167, 123969, 123924};
  for (int f = 0; f < 6; ++f) {
    StatusOr<Scan> scan = ReadKittiVelodyneBin(VelodynePath(f));
    ASSERT_TRUE(scan.ok()) << scan.status().ToString();
    EXPECT_EQ(scan->size(), expected[static_cast<size_t>(f)]) << "frame " << f;
  }
}

TEST(KittiVelodyneTest, PointsAreMetresAroundTheSensorWithReflectance) {
  StatusOr<Scan> scan = ReadKittiVelodyneBin(VelodynePath(0));
  ASSERT_TRUE(scan.ok()) << scan.status().ToString();
  double max_range = 0.0;
  float max_intensity = 0.f;
  size_t behind = 0;
  for (const PointXYZI& p : scan->points_sensor) {
    max_range = std::max(max_range, std::hypot(double{p.x}, double{p.y}));
    max_intensity = std::max(max_intensity, p.intensity);
    ASSERT_GE(p.intensity, 0.f);
    behind += p.x < 0.f;
  }
  EXPECT_GT(max_range, 50.0);   // an HDL-64 sees beyond 50 m in a street
  EXPECT_LT(max_range, 130.0);  // and not beyond ~120 m
  EXPECT_LE(max_intensity, 1.f);
  EXPECT_GT(max_intensity, 0.5f);
  EXPECT_GT(behind, scan->size() / 5);  // a full 360° sweep
}

TEST(KittiVelodyneTest, WriteReadRoundTrip) {
  testdata::TempDir tmp;
  Scan scan;
  scan.points_sensor = {{1.f, -2.f, 3.5f, 0.25f}, {-0.001f, 1e6f, -7.f, 0.99f}};
  ASSERT_TRUE(WriteKittiVelodyneBin(tmp.File("a.bin"), scan).ok());
  StatusOr<Scan> back = ReadKittiVelodyneBin(tmp.File("a.bin"));
  ASSERT_TRUE(back.ok()) << back.status().ToString();
  ASSERT_EQ(back->size(), 2u);
  EXPECT_EQ(back->points_sensor[1].y, 1e6f);
  EXPECT_EQ(back->points_sensor[0].intensity, 0.25f);
}

TEST(KittiVelodyneTest, MissingFileIsNotFound) {
  const std::string path = DataPath("kitti00-semantic-mini/velodyne/999999.bin");
  EXPECT_TRUE(IsErrorNaming(ReadKittiVelodyneBin(path).status(), StatusCode::kNotFound, path));
}

TEST(SemanticKittiTest, Frame0HoldsMovingMotorcyclistAndParkedCars) {
  StatusOr<Scan> scan = ReadKittiVelodyneBin(VelodynePath(0));
  ASSERT_TRUE(scan.ok());
  StatusOr<std::vector<SemanticLabel>> labels = ReadSemanticKittiLabels(LabelPath(0), scan->size());
  ASSERT_TRUE(labels.ok()) << labels.status().ToString();
  ASSERT_EQ(labels->size(), 124668u);
  std::map<uint16_t, size_t> per_class;
  std::map<DynamicType, size_t> per_type;
  std::map<uint16_t, size_t> moving_instances;
  size_t unlabeled = 0;
  size_t road = 0;
  for (const SemanticLabel& l : *labels) {
    ++per_class[l.semantic_class];
    ++per_type[DynamicTypeOfSemanticClass(l.semantic_class)];
    if (l.semantic_class == 255) ++moving_instances[l.instance_id];
    unlabeled += IsUnlabeledSemanticClass(l.semantic_class);
    road += IsRoadSemanticClass(l.semantic_class);
  }
  EXPECT_EQ(per_class[255], 88u);  // README: moving motorcyclist, 88 points in frame 0
  EXPECT_EQ(moving_instances.size(), 1u);
  EXPECT_EQ(moving_instances.begin()->first, 1u);  // instance 1
  EXPECT_GE(per_class[10], 4200u);  // README: ~4.2-4.7k car points
  EXPECT_LE(per_class[10], 4700u);
  EXPECT_EQ(per_type[DynamicType::kMoving], 88u);
  EXPECT_GE(per_type[DynamicType::kMovable], per_class[10]);
  EXPECT_LT(per_type[DynamicType::kMovable], 10000u);
  EXPECT_GT(per_type[DynamicType::kStatic], 100000u);
  EXPECT_GT(road, 10000u);  // a street scene: much road
  EXPECT_GT(unlabeled, 0u);
  EXPECT_LT(unlabeled, labels->size() / 4);
}

TEST(SemanticKittiTest, Frames1And2MovingCountsMatchReadme) {
  const std::array<size_t, 2> moving = {73, 72};
  for (int f = 1; f <= 2; ++f) {
    StatusOr<std::vector<SemanticLabel>> labels = ReadSemanticKittiLabels(LabelPath(f));
    ASSERT_TRUE(labels.ok()) << labels.status().ToString();
    size_t n = 0;
    for (const SemanticLabel& l : *labels) n += DynamicTypeOfSemanticClass(l.semantic_class) == DynamicType::kMoving;
    EXPECT_EQ(n, moving[static_cast<size_t>(f - 1)]) << "frame " << f;
  }
}

TEST(SemanticKittiTest, ClassMapping) {
  EXPECT_EQ(DynamicTypeOfSemanticClass(255), DynamicType::kMoving);
  EXPECT_EQ(DynamicTypeOfSemanticClass(252), DynamicType::kMoving);
  EXPECT_EQ(DynamicTypeOfSemanticClass(259), DynamicType::kMoving);
  EXPECT_EQ(DynamicTypeOfSemanticClass(251), DynamicType::kStatic);
  EXPECT_EQ(DynamicTypeOfSemanticClass(260), DynamicType::kStatic);
  for (uint16_t c : {10, 11, 13, 15, 16, 18, 20, 30, 31, 32}) {
    EXPECT_EQ(DynamicTypeOfSemanticClass(c), DynamicType::kMovable) << c;
  }
  for (uint16_t c : {0, 1, 40, 44, 48, 50, 51, 52, 60, 70, 71, 72, 80, 81, 99}) {
    EXPECT_EQ(DynamicTypeOfSemanticClass(c), DynamicType::kStatic) << c;
  }
  EXPECT_TRUE(IsUnlabeledSemanticClass(0));
  EXPECT_TRUE(IsUnlabeledSemanticClass(1));
  EXPECT_FALSE(IsUnlabeledSemanticClass(10));
  EXPECT_TRUE(IsRoadSemanticClass(40));
  EXPECT_TRUE(IsRoadSemanticClass(44));
  EXPECT_FALSE(IsRoadSemanticClass(48));
}

TEST(SemanticKittiTest, CountMismatchIsAnErrorNamingTheOffset) {
  const std::string path = LabelPath(0);
  EXPECT_TRUE(IsErrorNaming(ReadSemanticKittiLabels(path, 124669).status(), StatusCode::kDataLoss, path));
  EXPECT_TRUE(IsErrorNaming(ReadSemanticKittiLabels(path, 124667).status(),
                            StatusCode::kInvalidArgument, path, "offset 498668"));
}

TEST(SemanticKittiTest, SplitsClassAndInstance) {
  const std::string bytes("\x0a\x00\x07\x00\xff\x00\x01\x00", 8);
  StatusOr<std::vector<SemanticLabel>> labels = ParseSemanticKittiLabels(bytes, "mem");
  ASSERT_TRUE(labels.ok());
  ASSERT_EQ(labels->size(), 2u);
  EXPECT_EQ((*labels)[0].semantic_class, 10);
  EXPECT_EQ((*labels)[0].instance_id, 7);
  EXPECT_EQ((*labels)[1].semantic_class, 255);
  EXPECT_EQ((*labels)[1].instance_id, 1);
}

TEST(KittiOdometryTest, LidarFrame5IsAbout4p29MetresAhead) {
  StatusOr<std::vector<Transform3d>> cam = ReadKittiOdometryPoses(DataPath("kitti00-semantic-mini/poses.txt"));
  ASSERT_TRUE(cam.ok()) << cam.status().ToString();
  ASSERT_EQ(cam->size(), 6u);
  StatusOr<KittiOdometryCalib> calib = ReadKittiOdometryCalib(DataPath("kitti00-semantic-mini/calib.txt"));
  ASSERT_TRUE(calib.ok()) << calib.status().ToString();
  const std::vector<Transform3d> velo = LidarPosesFromCameraPoses(*cam, calib->T_cam0_velo);
  ASSERT_EQ(velo.size(), 6u);
  EXPECT_NEAR(velo[0].translation().norm(), 0.0, 1e-6);
  const Eigen::Vector3d t5 = velo[5].translation();
  EXPECT_NEAR(t5.x(), 4.29, 0.1);
  EXPECT_LT(std::abs(t5.y()), 0.3);
  EXPECT_LT(std::abs(t5.z()), 0.2);
  // Velodyne axes are cam0's permuted (x = z_cam, y = -x_cam, z = -y_cam), up to the lever arm.
  const Eigen::Vector3d c5 = (*cam)[5].translation();
  EXPECT_NEAR(t5.y(), -c5.x(), 0.05);
  EXPECT_NEAR(t5.z(), -c5.y(), 0.05);
  // Steady forward motion: each frame further ahead than the last.
  for (size_t i = 1; i < velo.size(); ++i) EXPECT_GT(velo[i].translation().x(), velo[i - 1].translation().x());
  // The camera poses themselves move along cam0's z (forward), not x.
  EXPECT_NEAR((*cam)[5].translation().z(), 4.291335, 1e-6);
  std::printf("lidar frame 5 in frame 0: t = (%.4f, %.4f, %.4f) m\n", t5.x(), t5.y(), t5.z());
}

TEST(KittiOdometryTest, FullCalibFileWithProjectionsIsAccepted) {
  testdata::TempDir tmp;
  const std::string path = tmp.File("calib.txt");
  const std::string p = "7.18856e+02 0 6.071928e+02 0 0 7.18856e+02 1.852157e+02 0 0 0 1 0\n";
  ASSERT_TRUE(testdata::WriteFile(path, "P0: " + p + "P1: " + p + "P2: " + p + "P3: " + p +
                                            "Tr: 1 0 0 0.5 0 1 0 0 0 0 1 0\n").ok());
  StatusOr<KittiOdometryCalib> calib = ReadKittiOdometryCalib(path);
  ASSERT_TRUE(calib.ok()) << calib.status().ToString();
  ASSERT_TRUE(calib->P[2].has_value());
  EXPECT_DOUBLE_EQ((*calib->P[2])(0, 0), 718.856);
  EXPECT_DOUBLE_EQ(calib->T_cam0_velo.translation().x(), 0.5);
}

}  // namespace
}  // namespace mapserver::readers
