// ENU trajectory CSV (readers/enu_trajectory_csv.h): a synthetic file and each error naming its line.
#include "readers/enu_trajectory_csv.h"

#include <gtest/gtest.h>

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

}  // namespace
}  // namespace mapserver::readers
