// ENU trajectory CSV (readers/enu_trajectory_csv.h): a synthetic file and each error naming its line.
#include "readers/enu_trajectory_csv.h"

#include <gtest/gtest.h>

#include <cmath>
#include <fstream>

#include "tests/testdata/testdata.h"

namespace mapserver::readers {
namespace {

std::string Write(const testdata::TempDir& dir, const std::string& text) {
  const std::string path = dir.File("t.csv");
  std::ofstream(path) << text;
  return path;
}

TEST(EnuTrajectoryCsvTest, ReadsTheOriginAndThePoses) {
  const testdata::TempDir dir;
  auto t = ReadEnuTrajectoryCsv(Write(dir,
                                      "# converted, SYNTHETIC test poses\n"
                                      "# origin: 48.98, 8.39, 116.3\n"
                                      "t_s,x_east_m,y_north_m,yaw_rad\r\n"
                                      "0.0,0.0,0.0,1.5\n\n"
                                      "0.1, 1.25, -2.5, 1.6\n"));
  ASSERT_TRUE(t.ok()) << t.status().ToString();
  EXPECT_DOUBLE_EQ(t->origin_lat_deg, 48.98);
  EXPECT_DOUBLE_EQ(t->origin_lon_deg, 8.39);
  EXPECT_DOUBLE_EQ(t->origin_alt_m, 116.3);
  ASSERT_EQ(t->poses.size(), 2u);
  EXPECT_DOUBLE_EQ(t->poses[1].t_s, 0.1);
  EXPECT_DOUBLE_EQ(t->poses[1].x_east_m, 1.25);
  EXPECT_DOUBLE_EQ(t->poses[1].y_north_m, -2.5);
  EXPECT_DOUBLE_EQ(t->poses[1].yaw_rad, 1.6);
}

TEST(EnuTrajectoryCsvTest, ErrorsNameTheLine) {
  const testdata::TempDir dir;
  const std::string header = "# origin: 48.98, 8.39, 116.3\nt_s,x_east_m,y_north_m,yaw_rad\n";
  const auto error = [&](const std::string& text) { return ReadEnuTrajectoryCsv(Write(dir, text)).status().message(); };
  EXPECT_NE(error("t_s,x_east_m,y_north_m,yaw_rad\n0,0,0,0\n").find("no '# origin"), std::string::npos);
  EXPECT_NE(error("# origin: 95, 8, 1\n").find("t.csv:1: expected '# origin"), std::string::npos);
  EXPECT_NE(error("# origin: 48, 8, 1\nt,x,y\n").find("t.csv:2: expected the header"), std::string::npos);
  EXPECT_NE(error(header + "0,0,0\n").find("t.csv:3: expected 4 finite numbers"), std::string::npos);
  EXPECT_NE(error(header + "0,0,0,nan\n").find("t.csv:3: expected 4 finite numbers"), std::string::npos);
  EXPECT_NE(error(header + "0,0,0,0\n0,1,1,0\n").find("t.csv:4: t_s must increase"), std::string::npos);
  EXPECT_EQ(ReadEnuTrajectoryCsv(dir.File("none.csv")).status().code(), StatusCode::kNotFound);
}

TEST(EnuTrajectoryCsvTest, ThreeDimensionalPosesWithOrWithoutAnOrigin) {
  const testdata::TempDir dir;
  // SYNTHETIC: a quarter turn about z, then about x.
  const double h = std::sqrt(0.5);
  auto csv = ReadPoseCsv(Write(dir, "t_s,x_m,y_m,z_m,qx,qy,qz,qw\n"
                                    "10.0,1,2,3,0,0," + std::to_string(h) + "," + std::to_string(h) + "\n"
                                    "10.1,1,2,3.5,2,0,0,2\n"));
  ASSERT_TRUE(csv.ok()) << csv.status().ToString();
  EXPECT_FALSE(csv->origin.has_value());
  ASSERT_EQ(csv->rows.size(), 2u);
  EXPECT_TRUE(csv->rows[0].position_m.isApprox(Eigen::Vector3d(1, 2, 3)));
  EXPECT_NEAR(csv->rows[0].yaw_rad, M_PI / 2, 1e-6);
  EXPECT_NEAR(csv->rows[1].rotation.w(), h, 1e-12);  // normalised
  EXPECT_NEAR(csv->rows[1].yaw_rad, 0.0, 1e-12);
  EXPECT_FALSE(ReadEnuTrajectoryCsv(Write(dir, "t_s,x_m,y_m,z_m,qx,qy,qz,qw\n0,0,0,0,0,0,0,1\n")).ok());
  auto with_origin = ReadEnuTrajectoryCsv(Write(dir, "# origin: 48.98, 8.39, 116.3\nt_s,x_m,y_m,z_m,qx,qy,qz,qw\n"
                                                     "0,4,5,6,0,0," + std::to_string(h) + "," + std::to_string(h) + "\n"));
  ASSERT_TRUE(with_origin.ok()) << with_origin.status().ToString();
  EXPECT_NEAR(with_origin->poses[0].yaw_rad, M_PI / 2, 1e-6);
  const auto error = [&](const std::string& text) { return ReadPoseCsv(Write(dir, text)).status().message(); };
  EXPECT_NE(error("t_s,x_m,y_m,z_m,qx,qy,qz,qw\n0,0,0,0,0,0,0\n").find("t.csv:2: expected 8 finite numbers"),
            std::string::npos);
  EXPECT_NE(error("t_s,x_m,y_m,z_m,qx,qy,qz,qw\n0,0,0,0,0,0,0,0\n").find("t.csv:2: qx, qy, qz, qw: expected a unit"),
            std::string::npos);
}

}  // namespace
}  // namespace mapserver::readers
