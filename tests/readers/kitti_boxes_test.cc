// KITTI object frames (kitti-object-2frames): calib, box labels, points in boxes, camera view.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <numbers>

#include "readers/kitti_boxes.h"
#include "readers/kitti_calib.h"
#include "readers/kitti_velodyne.h"
#include "tests/readers/readers_test_util.h"
#include "tests/testdata/testdata.h"

namespace mapserver::readers {
namespace {

using testdata::DataPath;

std::string ObjectPath(const std::string& folder, const std::string& frame, const std::string& ext) {
  return DataPath("kitti-object-2frames/" + folder + "/" + frame + ext);
}

TEST(KittiCalibTest, ReadsObjectCalib) {
  StatusOr<KittiCalib> calib = ReadKittiCalib(ObjectPath("calib", "000002", ".txt"));
  ASSERT_TRUE(calib.ok()) << calib.status().ToString();
  EXPECT_DOUBLE_EQ(calib->P[2](0, 0), 721.5377);
  EXPECT_DOUBLE_EQ(calib->P[2](0, 3), 44.85728);
  EXPECT_DOUBLE_EQ(calib->P[3](0, 3), -339.5242);
  EXPECT_DOUBLE_EQ(calib->R_rect_cam0(0, 1), 0.00983776);
  EXPECT_DOUBLE_EQ(calib->T_cam0_velo.matrix()(0, 1), -0.9999714);
  EXPECT_DOUBLE_EQ(calib->T_cam0_velo.translation().z(), -0.2717806);
  ASSERT_TRUE(calib->T_velo_imu.has_value());
  EXPECT_DOUBLE_EQ(calib->T_velo_imu->translation().x(), -0.8086759);
  // velo -> rect and back is the identity.
  const Eigen::Vector3d p(10.0, -2.0, 1.0);
  EXPECT_TRUE((calib->T_velo_rect() * (calib->T_rect_velo() * p)).isApprox(p, 1e-12));
  // A point 10 m ahead of the Velodyne is ~10 m along the camera's z (forward).
  EXPECT_NEAR((calib->T_rect_velo() * Eigen::Vector3d(10, 0, 0)).z(), 10.0 - 0.27, 0.05);
}

TEST(KittiCalibTest, AcceptsSpellingVariantsAndMissingColons) {
  testdata::TempDir tmp;
  const std::string path = tmp.File("calib.txt");
  const std::string p = "700 0 600 0 0 700 170 0 0 0 1 0\n";
  ASSERT_TRUE(testdata::WriteFile(path, "P0 " + p + "P1 " + p + "P2: " + p + "P3 : " + p +
                                            "R_rect 1 0 0 0 1 0 0 0 1\n"
                                            "Tr_velo_cam 0 -1 0 0 0 0 -1 0 1 0 0 0\n"
                                            "Tr_imu_velo 1 0 0 -0.8 0 1 0 0.3 0 0 1 -0.8\n"
                                            "calib_time: 09-Jan-2012 14:00:37\n").ok());
  StatusOr<KittiCalib> calib = ReadKittiCalib(path);
  ASSERT_TRUE(calib.ok()) << calib.status().ToString();
  EXPECT_DOUBLE_EQ(calib->P[3](1, 2), 170.0);
  EXPECT_DOUBLE_EQ(calib->T_cam0_velo.matrix()(2, 0), 1.0);
  ASSERT_TRUE(calib->T_velo_imu.has_value());
  EXPECT_DOUBLE_EQ(calib->T_velo_imu->translation().y(), 0.3);
}

TEST(KittiBoxesTest, ReadsObjectLabels) {
  StatusOr<std::vector<KittiObjectLabel>> labels = ReadKittiObjectLabels(ObjectPath("label_2", "000002", ".txt"));
  ASSERT_TRUE(labels.ok()) << labels.status().ToString();
  ASSERT_EQ(labels->size(), 2u);  // README: Car x1, Misc x1
  EXPECT_EQ((*labels)[0].type, "Misc");
  const KittiObjectLabel& car = (*labels)[1];
  EXPECT_EQ(car.type, "Car");
  EXPECT_DOUBLE_EQ(car.bbox_px[0], 657.39);
  EXPECT_DOUBLE_EQ(car.height_m, 1.41);
  EXPECT_DOUBLE_EQ(car.width_m, 1.58);
  EXPECT_DOUBLE_EQ(car.length_m, 4.36);
  EXPECT_DOUBLE_EQ(car.location_rect.z(), 34.38);
  EXPECT_DOUBLE_EQ(car.rotation_y_rad, -1.58);
  EXPECT_EQ(car.frame, -1);
  EXPECT_FALSE(car.IsDontCare());
  EXPECT_TRUE(car.HasBox3d());
}

TEST(KittiBoxesTest, Frame000002CarBoxHoldsPoints) {
  StatusOr<Scan> scan = ReadKittiVelodyneBin(ObjectPath("velodyne", "000002", ".bin"));
  ASSERT_TRUE(scan.ok()) << scan.status().ToString();
  EXPECT_EQ(scan->size(), 126891u);  // README
  StatusOr<KittiCalib> calib = ReadKittiCalib(ObjectPath("calib", "000002", ".txt"));
  ASSERT_TRUE(calib.ok());
  StatusOr<std::vector<KittiObjectLabel>> labels = ReadKittiObjectLabels(ObjectPath("label_2", "000002", ".txt"));
  ASSERT_TRUE(labels.ok());
  const auto count = [&](double grow_m) {
    std::vector<size_t> n(labels->size(), 0);
    for (int b : LabelPointsWithBoxes(*scan, *labels, *calib, grow_m)) {
      if (b >= 0) ++n[static_cast<size_t>(b)];
    }
    return n;
  };
  const std::vector<size_t> n0 = count(0.0);
  const std::vector<size_t> n4 = count(0.4);
  std::printf("000002: Misc %zu (grown %zu), Car %zu (grown %zu)\n", n0[0], n4[0], n0[1], n4[1]);
  // The car stands 34 m away (about 30 x 43 px in the image): some tens of returns, not hundreds.
  EXPECT_GT(n0[1], 50u);
  EXPECT_LT(n0[1], 300u);
  EXPECT_GT(n0[0], 1000u);  // the Misc object at 8.6 m fills its box
  EXPECT_LT(n0[0], 3000u);
  EXPECT_GE(n4[1], n0[1]);  // growth only adds points
  EXPECT_GE(n4[0], n0[0]);
  // Every point in the car box agrees with the single-point test and the box in Velodyne.
  const BoxVelo box = BoxToVelodyne((*labels)[1], *calib);
  EXPECT_NEAR(box.center_velo.x(), 34.38 + 0.27, 0.5);  // ~34.7 m ahead
  EXPECT_NEAR(box.yaw_rad, 1.58 - std::numbers::pi / 2, 1e-9);  // -rotation_y - pi/2
  const std::vector<int> index = LabelPointsWithBoxes(*scan, *labels, *calib);
  for (size_t i = 0; i < scan->size(); ++i) {
    if (index[i] != 1) continue;
    const PointXYZI& p = scan->points_sensor[i];
    const Eigen::Vector3d v(p.x, p.y, p.z);
    ASSERT_TRUE(PointInBox(v, (*labels)[1], *calib));
    ASSERT_TRUE(InCameraFov(v, *calib));
    // Within the box's horizontal footprint around its centre in the Velodyne frame.
    const Eigen::Vector2d d = (v - box.center_velo).head<2>();
    ASSERT_LE(d.norm(), std::hypot(box.length_m, box.width_m) / 2 + 0.05);
    ASSERT_LE(std::abs(v.z() - box.center_velo.z()), box.height_m / 2 + 0.05);
  }
}

TEST(KittiBoxesTest, Frame000000PedestrianBox) {
  StatusOr<Scan> scan = ReadKittiVelodyneBin(ObjectPath("velodyne", "000000", ".bin"));
  ASSERT_TRUE(scan.ok());
  EXPECT_EQ(scan->size(), 115384u);  // README
  StatusOr<KittiCalib> calib = ReadKittiCalib(ObjectPath("calib", "000000", ".txt"));
  ASSERT_TRUE(calib.ok());
  StatusOr<std::vector<KittiObjectLabel>> labels = ReadKittiObjectLabels(ObjectPath("label_2", "000000", ".txt"));
  ASSERT_TRUE(labels.ok());
  ASSERT_EQ(labels->size(), 1u);
  EXPECT_EQ((*labels)[0].type, "Pedestrian");
  size_t n = 0;
  for (int b : LabelPointsWithBoxes(*scan, *labels, *calib)) n += b == 0;
  std::printf("000000: Pedestrian %zu points\n", n);
  EXPECT_GT(n, 50u);
  EXPECT_LT(n, 3000u);
}

TEST(KittiBoxesTest, SyntheticBoxGeometry) {
  // Identity calibration up to the axis change velo -> camera (x right, y down, z forward).
  KittiCalib calib;
  calib.T_cam0_velo.matrix() << 0, -1, 0, 0, 0, 0, -1, 0, 1, 0, 0, 0, 0, 0, 0, 1;
  calib.P[2] << 700, 0, 600, 0, 0, 700, 180, 0, 0, 0, 1, 0;
  KittiObjectLabel box;
  box.type = "Car";
  box.height_m = 1.5;
  box.width_m = 2.0;
  box.length_m = 4.0;
  box.location_rect = Eigen::Vector3d(0.0, 1.0, 10.0);  // bottom 1 m below the camera, 10 m ahead
  box.rotation_y_rad = 0.0;  // length along camera x = Velodyne -y
  // Box centre in Velodyne: x 10, y 0, z -(1 - 0.75) = -0.25.
  EXPECT_TRUE(BoxToVelodyne(box, calib).center_velo.isApprox(Eigen::Vector3d(10, 0, -0.25), 1e-12));
  EXPECT_TRUE(PointInBox({10.0, 1.9, -0.25}, box, calib));    // along the length (y_velo)
  EXPECT_FALSE(PointInBox({10.0, 2.1, -0.25}, box, calib));
  EXPECT_TRUE(PointInBox({10.9, 0.0, -0.25}, box, calib));    // across the width (x_velo)
  EXPECT_FALSE(PointInBox({11.1, 0.0, -0.25}, box, calib));
  EXPECT_TRUE(PointInBox({11.1, 0.0, -0.25}, box, calib, 0.4));  // grown by 0.2 m per side
  EXPECT_FALSE(PointInBox({11.3, 0.0, -0.25}, box, calib, 0.4));
  EXPECT_FALSE(PointInBox({10.0, 0.0, -1.1}, box, calib, 0.4));  // never grown vertically
  EXPECT_TRUE(PointInBox({10.0, 0.0, 0.45}, box, calib));
  EXPECT_FALSE(PointInBox({10.0, 0.0, 0.55}, box, calib));
  box.rotation_y_rad = std::numbers::pi / 2;  // now the length runs along x_velo
  EXPECT_TRUE(PointInBox({11.9, 0.0, -0.25}, box, calib));
  EXPECT_FALSE(PointInBox({10.0, 1.9, -0.25}, box, calib));
  // Camera view: ahead in view, behind and far to the side out of it.
  EXPECT_TRUE(InCameraFov({10.0, 0.0, 0.0}, calib));
  EXPECT_FALSE(InCameraFov({-10.0, 0.0, 0.0}, calib));
  EXPECT_FALSE(InCameraFov({1.0, 10.0, 0.0}, calib));
  EXPECT_FALSE(InCameraFov({10.0, 0.0, 5.0}, calib));  // above the image top
}

TEST(KittiBoxesTest, TrackingLabelsParse) {
  StatusOr<std::vector<KittiObjectLabel>> labels =
      ReadKittiTrackingLabels(DataPath("kitti-tracking-0000/label_02/0000.txt"));
  ASSERT_TRUE(labels.ok()) << labels.status().ToString();
  ASSERT_EQ(labels->size(), 1089u);
  const KittiObjectLabel& van = (*labels)[2];  // "0 0 Van 0 0 -1.793451 ..."
  EXPECT_EQ(van.frame, 0);
  EXPECT_EQ(van.track_id, 0);
  EXPECT_EQ(van.type, "Van");
  EXPECT_DOUBLE_EQ(van.location_rect.z(), 13.410495);
  EXPECT_DOUBLE_EQ(van.rotation_y_rad, -2.115488);
  EXPECT_TRUE((*labels)[0].IsDontCare());
  EXPECT_EQ((*labels)[0].track_id, -1);
  const std::vector<KittiObjectLabel> frame0 = LabelsOfFrame(*labels, 0);
  ASSERT_EQ(frame0.size(), 5u);
  for (const KittiObjectLabel& l : frame0) EXPECT_EQ(l.frame, 0);
}

}  // namespace
}  // namespace mapserver::readers
