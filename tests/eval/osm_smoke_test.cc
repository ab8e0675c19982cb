// Runs `mapeval osm --quick --json` (binary from MAPSERVER_BIN_DIR) on the real Karlsruhe extract
// and the real KITTI drive with synthetic scans, and checks its JSON.
#include <gtest/gtest.h>

#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <iomanip>
#include <nlohmann/json.hpp>
#include <string>

#include "readers/kitti_oxts.h"
#include "server/core/localization/geo_projection.h"
#include "tests/testdata/testdata.h"

namespace {

using nlohmann::json;

std::string MapevalPath() {
  const char* dir = std::getenv("MAPSERVER_BIN_DIR");
  return std::string(dir != nullptr && *dir != '\0' ? dir : MAPSERVER_DEFAULT_BIN_DIR) + "/mapeval";
}

void ExpectGroup(const json& g, const std::string& what) {
  for (const char* f : {"mean_error_m", "median_error_m", "p95_error_m", "realtime_factor", "ms_per_update"}) {
    ASSERT_TRUE(g.contains(f) && g[f].is_number()) << what << " " << f;
    EXPECT_GE(g[f].get<double>(), 0.0) << what << " " << f;
  }
  EXPECT_EQ(g["runs"].get<int>(), 2) << what;
  EXPECT_TRUE(g.contains("converged_runs")) << what;
  EXPECT_TRUE(g.contains("time_to_converge_s")) << what;
  EXPECT_LE(g["median_error_m"].get<double>(), g["p95_error_m"].get<double>()) << what;
}

TEST(OsmSmokeTest, QuickRunReportsEveryMethodTaskAndSetting) {
  mapserver::testdata::TempDir dir;
  int status = 0;
  const std::string out = mapserver::testdata::RunShellCommand(
      MapevalPath() + " osm --quick --json --png-dir " + dir.path(), &status);
  ASSERT_EQ(status, 0) << out;
  const json j = json::parse(out, nullptr, false);
  ASSERT_FALSE(j.is_discarded()) << out;
  EXPECT_EQ(j["command"], "osm");
  EXPECT_TRUE(j["quick"].get<bool>());
  EXPECT_EQ(j["data"]["frames"].get<int>(), 1000);
  EXPECT_NE(j["synthetic"]["scans"].get<std::string>().find("SYNTHETIC"), std::string::npos);
  for (const char* task : {"tracking", "global"}) {
    for (const char* setting : {"err0", "offroad"}) {
      for (const char* method : {"ours", "dist2street", "chamfer"}) {
        ExpectGroup(j["results"][task][setting][method], std::string(task) + "/" + setting + "/" + method);
      }
    }
    ExpectGroup(j["results"][task]["err20"]["ours"], std::string(task) + "/err20/ours");
  }
  // With a perfect classification, tracking on the real drive stays within a few metres (the
  // issue's target is 3 m over the whole drive; the quick run includes the 20 m start spread).
  EXPECT_LT(j["results"]["tracking"]["err0"]["ours"]["mean_error_m"].get<double>(), 5.0);
  EXPECT_LT(j["results"]["tracking"]["err0"]["ours"]["median_error_m"].get<double>(), 3.0);
  for (const char* t : {"tracking_mean_error_m", "ours_beats_both_baselines", "realtime_factor_2000_particles",
                        "global_converged_runs"}) {
    EXPECT_TRUE(j["targets"].contains(t)) << t;
  }
  ASSERT_TRUE(j["pngs"].is_array());
  EXPECT_EQ(j["pngs"].size(), 6u);
  for (const json& p : j["pngs"]) EXPECT_TRUE(std::filesystem::exists(p.get<std::string>())) << p;
}

// Inputs given explicitly, under names that are not the shared data's (issue 21): the report
// names what was read, and a missing input is an error naming its flag.
TEST(OsmSmokeTest, ExplicitInputsUnderOtherNamesAreWhatTheReportNames) {
  mapserver::testdata::TempDir dir;
  const std::string data = mapserver::testdata::DataPath("");
  std::filesystem::create_directories(dir.File("gt"));
  std::filesystem::create_directory_symlink(data + "/gps/kitti_raw_oxts/2011_09_30_drive_0028_oxts",
                                            dir.File("gt/my_drive_oxts"));
  std::filesystem::create_symlink(data + "/osm/OSM_2011_09_30_drive_0028_small.xml", dir.File("area.osm"));
  int status = 0;
  const std::string out = mapserver::testdata::RunShellCommand(
      MapevalPath() + " osm --json --osm " + dir.File("area.osm") + " --trajectory " + dir.File("gt/my_drive_oxts/") +
          " --layer foot --runs 1 --max-frames 200 --no-global --no-offroad --methods ours --error-rates 0 --png-dir " +
          dir.File("png"),
      &status);
  ASSERT_EQ(status, 0) << out;
  const json j = json::parse(out, nullptr, false);
  ASSERT_FALSE(j.is_discarded()) << out;
  EXPECT_EQ(j["data"]["drive"], "my_drive_oxts");
  EXPECT_EQ(j["data"]["distance_field"]["layers"], "foot");
  EXPECT_EQ(j["data"]["map"].get<std::string>().rfind(dir.File("area.osm"), 0), 0u) << j["data"]["map"];
  EXPECT_EQ(j["data"]["trajectory"].get<std::string>().rfind(dir.File("gt/my_drive_oxts "), 0), 0u)
      << j["data"]["trajectory"];
  EXPECT_EQ(j["data"]["frames"].get<int>(), 200);

  const std::string missing = mapserver::testdata::RunShellCommand(
      MapevalPath() + " osm --quick --json --osm " + dir.File("none.osm") + " 2>&1", &status);
  EXPECT_NE(status, 0);
  EXPECT_NE(missing.find("--osm: " + dir.File("none.osm")), std::string::npos) << missing;
  const std::string no_trajectory = mapserver::testdata::RunShellCommand(
      MapevalPath() + " osm --quick --json --trajectory " + dir.File("none") + " 2>&1", &status);
  EXPECT_NE(status, 0);
  EXPECT_NE(no_trajectory.find("--trajectory: " + dir.File("none")), std::string::npos) << no_trajectory;
}

// The same drive as a CSV of ENU poses (converted here from the real OXTS fixes through the
// ENU frame at the first fix; labelled as converted): the same frames, and tracking as close.
TEST(OsmSmokeTest, ACsvTrajectoryInEnuRunsLikeTheOxtsItWasConvertedFrom) {
  mapserver::testdata::TempDir dir;
  const std::string data = mapserver::testdata::DataPath("");
  const std::string oxts = data + "/gps/kitti_raw_oxts/2011_09_30_drive_0028_oxts";
  auto records = mapserver::readers::ReadKittiOxtsDir(oxts);
  ASSERT_TRUE(records.ok()) << records.status().ToString();
  const auto& r0 = records->front();
  auto projection = mapserver::localization::GeoProjection::Create({r0.lat_deg, r0.lon_deg, r0.alt_m});
  ASSERT_TRUE(projection.ok());
  {
    std::ofstream csv(dir.File("drive0028_converted.csv"));
    csv << "# CONVERTED from the real KITTI OXTS of 2011_09_30_drive_0028 (ENU at its first fix)\n";
    csv << std::setprecision(17) << "# origin: " << r0.lat_deg << ", " << r0.lon_deg << ", " << r0.alt_m << "\n";
    csv << "t_s,x_east_m,y_north_m,yaw_rad\n";
    for (const auto& r : *records) {
      const Eigen::Vector2d p = projection->ToMap2d(r.lat_deg, r.lon_deg);
      csv << r.timestamp_s << "," << p.x() << "," << p.y() << "," << r.yaw_rad << "\n";
    }
  }
  const std::string common = " osm --json --osm " + data + "/osm/OSM_2011_09_30_drive_0028_small.xml" +
                             " --runs 1 --max-frames 200 --no-global --no-offroad --methods ours --error-rates 0 --png-dir " +
                             dir.File("png");
  int status = 0;
  const std::string from_csv = mapserver::testdata::RunShellCommand(
      MapevalPath() + common + " --trajectory-format csv-enu --trajectory " + dir.File("drive0028_converted.csv"), &status);
  ASSERT_EQ(status, 0) << from_csv;
  const std::string from_oxts =
      mapserver::testdata::RunShellCommand(MapevalPath() + common + " --trajectory " + oxts, &status);
  ASSERT_EQ(status, 0) << from_oxts;
  const json a = json::parse(from_csv, nullptr, false), b = json::parse(from_oxts, nullptr, false);
  ASSERT_FALSE(a.is_discarded() || b.is_discarded());
  EXPECT_EQ(a["data"]["drive"], "drive0028_converted");
  EXPECT_NE(a["data"]["trajectory"].get<std::string>().find("CSV of ENU poses"), std::string::npos);
  EXPECT_EQ(a["data"]["frames"], b["data"]["frames"]);
  EXPECT_NEAR(a["data"]["duration_s"].get<double>(), b["data"]["duration_s"].get<double>(), 1e-6);
  // The odometry comes from differenced poses instead of the OXTS speeds: close, not equal.
  const double csv_error = a["results"]["tracking"]["err0"]["ours"]["mean_error_m"].get<double>();
  const double oxts_error = b["results"]["tracking"]["err0"]["ours"]["mean_error_m"].get<double>();
  EXPECT_LT(csv_error, 5.0);
  EXPECT_NEAR(csv_error, oxts_error, 2.0);
}

// A SYNTHETIC pedestrian route on the real Monaco network (no trajectory goes with that map): the
// route is on the foot roads, the report says it is synthetic, and the global start finds it.
TEST(OsmSmokeTest, ASyntheticFootRouteOnAnotherCitysNetworkIsLocalized) {
  mapserver::testdata::TempDir dir;
  const std::string data = mapserver::testdata::DataPath("");
  int status = 0;
  const std::string out = mapserver::testdata::RunShellCommand(
      MapevalPath() + " osm --json --osm " + data + "/osm/monaco.osm.pbf --synthetic-route 300 --layer foot" +
          " --runs 2 --no-tracking --no-offroad --methods ours --error-rates 0 --png-dir " + dir.File("png"),
      &status);
  ASSERT_EQ(status, 0) << out;
  const json j = json::parse(out, nullptr, false);
  ASSERT_FALSE(j.is_discarded()) << out;
  EXPECT_NE(j["data"]["drive"].get<std::string>().find("SYNTHETIC foot route"), std::string::npos) << j["data"]["drive"];
  EXPECT_NE(j["data"]["trajectory"].get<std::string>().find("SYNTHETIC ground truth"), std::string::npos);
  // 300 m at 1.4 m/s, 10 Hz.
  EXPECT_NEAR(j["data"]["frames"].get<double>(), 300.0 / 0.14, 2.0);
  EXPECT_LT(j["data"]["truth_distance_to_road_m"]["p95"].get<double>(), 0.75);  // on the foot roads
  const json& g = j["results"]["global"]["err0"]["ours"];
  EXPECT_EQ(g["converged_runs"].get<int>(), 2);
  ASSERT_TRUE(g["global_phase"]["realtime_factor"].is_number());
  EXPECT_GT(g["global_phase"]["realtime_factor"].get<double>(), 0.0);
  ASSERT_EQ(g["global_phase"]["duration_s_per_run"].size(), 2u);
  // KLD-sampling: fewer particles on average in the global phase than the 20000 it starts with.
  for (const json& n : g["global_phase"]["mean_particles_per_run"]) EXPECT_LT(n.get<double>(), 20000.0);
  EXPECT_TRUE(j["targets"].contains("global_phase_realtime_factor"));

  // The start anywhere in the network's bounding box is reported with that box.
  const std::string bbox = mapserver::testdata::RunShellCommand(
      MapevalPath() + " osm --json --start bbox --runs 1 --max-frames 200 --no-tracking --no-offroad --methods ours" +
          " --error-rates 0 --png-dir " + dir.File("png"),
      &status);
  ASSERT_EQ(status, 0) << bbox;
  const json b = json::parse(bbox, nullptr, false);
  ASSERT_FALSE(b.is_discarded()) << bbox;
  ASSERT_TRUE(b["config"]["global"]["bbox_m"].is_array());
  EXPECT_GT(b["config"]["global"]["bbox_m"][0].get<double>(), 500.0);
  const std::string bad = mapserver::testdata::RunShellCommand(MapevalPath() + " osm --json --start everywhere 2>&1", &status);
  EXPECT_NE(status, 0);
  EXPECT_NE(bad.find("--start"), std::string::npos) << bad;
}

}  // namespace
