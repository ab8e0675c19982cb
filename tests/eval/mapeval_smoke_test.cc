// Runs the mapeval binary (from MAPSERVER_BIN_DIR) and checks the structure of its JSON.
#include <gtest/gtest.h>

#include <array>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <nlohmann/json.hpp>
#include <string>

#include "tests/testdata/testdata.h"

namespace {

using nlohmann::json;

std::string MapevalPath() {
  const char* dir = std::getenv("MAPSERVER_BIN_DIR");
  return std::string(dir != nullptr && *dir != '\0' ? dir : MAPSERVER_DEFAULT_BIN_DIR) + "/mapeval";
}

// stdout of `command`, and its exit status.
std::string RunCommand(const std::string& command, int* status) {
  return mapserver::testdata::RunShellCommand(command, status);
}

void ExpectTable(const json& t, const std::string& what) {
  ASSERT_TRUE(t.contains("table")) << what;
  const json& r = t["table"]["r"];
  ASSERT_EQ(r.size(), 3u) << what;
  for (const json& row : r) {
    ASSERT_EQ(row.size(), 3u) << what;
    for (const json& v : row) {
      ASSERT_TRUE(v.is_number()) << what;
      EXPECT_GE(v.get<double>(), 0.0) << what;
      EXPECT_LE(v.get<double>(), 1.0) << what;
    }
  }
  const double score = t["score"].get<double>();
  EXPECT_GT(score, 0.0) << what;
  EXPECT_LE(score, 1.0) << what;
}

TEST(MapevalSmokeTest, BreakpointsQuickPrintsTablesScoresAndP0s) {
  int status = 0;
  const std::string out = RunCommand(MapevalPath() + " breakpoints --json --quick", &status);
  ASSERT_EQ(status, 0) << out;
  const json j = json::parse(out, nullptr, false);
  ASSERT_FALSE(j.is_discarded()) << out;
  EXPECT_EQ(j["measurement_source"], "synthetic-noisy-labels (label-derived, not an estimator)");
  EXPECT_EQ(j["command"], "breakpoints");
  for (const char* mode : {"types", "types+miss"}) {
    for (const char* data : {"all_data", "filtered"}) {
      const std::string what = std::string(mode) + "/" + data;
      ASSERT_TRUE(j["modes"].contains(mode)) << what;
      const json& v = j["modes"][mode][data];
      for (const char* method : {"entropy_mean_of_entropies", "entropy_of_mean", "probabilistic"}) {
        ExpectTable(v["test"][method], what + "/" + method);
      }
      const double p0 = v["learned_p0"]["p0"].get<double>();
      EXPECT_GE(p0, 0.0) << what;
      EXPECT_LE(p0, 1.0) << what;
      EXPECT_EQ(j["learned_p0"][what]["p0"].get<double>(), p0) << what;
      // Real labelled points: every type has measurements in both splits.
      for (const char* type : {"static", "movable", "moving"}) {
        EXPECT_GT(v["train_pools"]["used"][type].get<size_t>(), 0u) << what << type;
        EXPECT_GT(v["test_pools"]["used"][type].get<size_t>(), 0u) << what << type;
      }
    }
  }
  // On correctly classified measurements the learned probabilistic method does better.
  EXPECT_GT(j["modes"]["types"]["filtered"]["test"]["probabilistic"]["score"].get<double>(),
            j["modes"]["types"]["all_data"]["test"]["probabilistic"]["score"].get<double>());
}

TEST(MapevalSmokeTest, RejectsAnUnknownSource) {
  int status = 0;
  RunCommand(MapevalPath() + " breakpoints --json --quick --source network 2>/dev/null", &status);
  EXPECT_NE(status, 0);
}

}  // namespace

namespace {

TEST(MapevalSmokeTest, DynamicsQuickScoresTheLearnedEstimatorsOnHeldOutScans) {
  const std::string png_dir = ::testing::TempDir();
  int status = 0;
  const std::string out = RunCommand(
      MapevalPath() + " dynamics --json --quick --methods diffseq forest cnn --map-evidence none --png-dir " + png_dir,
      &status);
  ASSERT_EQ(status, 0) << out;
  const json j = json::parse(out, nullptr, false);
  ASSERT_FALSE(j.is_discarded()) << out;
  ASSERT_EQ(j["datasets"].size(), 1u);
  const json& d = j["datasets"][0];
  EXPECT_EQ(d["classes"], 3);
  for (const char* m : {"diffseq", "forest", "cnn"}) {
    const json& r = d["methods"][m];
    ASSERT_TRUE(r.contains("iou")) << m;
    EXPECT_GT(r["iou"]["static"].get<double>(), 0.5) << m;
    ASSERT_EQ(r["confusion_truth_by_predicted"].size(), 3u) << m;
  }
  // The learned estimators find parked cars; the motion prior cannot.
  EXPECT_GT(d["methods"]["cnn"]["iou"]["movable"].get<double>(), 0.3);
  EXPECT_GT(d["methods"]["forest"]["iou"]["movable"].get<double>(), 0.3);
  EXPECT_LT(d["methods"]["diffseq"]["iou"]["movable"].get<double>(), 0.01);
  FILE* png = std::fopen(d["pr_curve_png"].get<std::string>().c_str(), "rb");
  ASSERT_NE(png, nullptr);
  std::fclose(png);
  EXPECT_FALSE(d["methods"].contains("cnn+map"));  // --map-evidence none
}

TEST(MapevalSmokeTest, DynamicsWithTheMapFusesEvidenceOfTheScansBeforeEachTestScan) {
  int status = 0;
  const std::string out =
      RunCommand(MapevalPath() + " dynamics --json --quick --methods cnn --png-dir " + ::testing::TempDir(), &status);
  ASSERT_EQ(status, 0) << out;
  const json j = json::parse(out, nullptr, false);
  ASSERT_FALSE(j.is_discarded()) << out;
  EXPECT_NE(j["map_evidence_model"].get<std::string>().find("map_evidence.json"), std::string::npos);
  const json& d = j["datasets"][0];
  ASSERT_TRUE(d.contains("map_evidence"));
  const json& plain = d["methods"]["cnn"];
  const json& fused = d["methods"]["cnn+map"];
  ASSERT_TRUE(fused.contains("iou")) << d.dump();
  // Scored on the same points; the map of scans 0..69 covers nearly all of them.
  EXPECT_EQ(fused["points"], plain["points"]);
  EXPECT_GT(fused["scored_points_in_known_cells_share"].get<double>(), 0.9);
  EXPECT_GT(fused["ms_per_scan_map_evidence"].get<double>(), 0.0);
  // The fusion changes decisions (a model of zeros would not) without ruining the estimator.
  EXPECT_NE(fused["confusion_truth_by_predicted"], plain["confusion_truth_by_predicted"]);
  EXPECT_GT(fused["iou"]["mean"].get<double>(), plain["iou"]["mean"].get<double>() - 0.05);
}

TEST(MapevalSmokeTest, DynamicsAtFewerBeamsScoresDerivedScansWithTheSensorsImage) {
  int status = 0;
  const std::string out = RunCommand(MapevalPath() + " dynamics --json --quick --methods diffseq cnn --map-evidence none " +
                                         "--beams 64,16 --png-dir " + ::testing::TempDir() + "/beams",
                                     &status);
  ASSERT_EQ(status, 0) << out;
  const json j = json::parse(out, nullptr, false);
  ASSERT_FALSE(j.is_discarded()) << out;
  ASSERT_EQ(j["datasets"].size(), 2u);
  const json& full = j["datasets"][0];
  const json& derived = j["datasets"][1];
  EXPECT_EQ(full["beams"], 64);
  EXPECT_EQ(derived["beams"], 16);
  EXPECT_NE(derived["name"].get<std::string>().find("16 beams, derived"), std::string::npos);
  EXPECT_NE(derived["description"].get<std::string>().find("DERIVED"), std::string::npos);
  EXPECT_EQ(derived["range_image"]["height"], 16);
  // Every 4th ring: about a quarter of the labelled points, with the same scans scored.
  const double full_static = full["labelled_points"]["static"].get<double>();
  const double derived_static = derived["labelled_points"]["static"].get<double>();
  EXPECT_GT(derived_static, 0.2 * full_static);
  EXPECT_LT(derived_static, 0.3 * full_static);
  EXPECT_EQ(derived["scored_scans"], full["scored_scans"]);
  // The CNN (its committed 16-row model) still finds parked cars in 16-beam scans.
  EXPECT_GT(derived["methods"]["cnn"]["iou"]["movable"].get<double>(), 0.2);
  int bad = 0;
  RunCommand(MapevalPath() + " dynamics --json --quick --methods diffseq --beams 24 2>/dev/null", &bad);
  EXPECT_NE(bad, 0);
}

// Sets given explicitly, under folder names that are not the shared data's (issue 21): the
// report names the folders read and what they held.
TEST(MapevalSmokeTest, DynamicsScoresExplicitSetsAndNamesTheirFolders) {
  const mapserver::testdata::TempDir dir;
  std::filesystem::create_directory_symlink(mapserver::testdata::DataPath("kitti-object-2frames"), dir.File("objs"));
  int status = 0;
  const std::string out = RunCommand(MapevalPath() + " dynamics --json --methods diffseq --map-evidence none --set mine=" +
                                         dir.File("objs") + ":kitti-object --png-dir " + dir.File("png"),
                                     &status);
  ASSERT_EQ(status, 0) << out;
  const json j = json::parse(out, nullptr, false);
  ASSERT_FALSE(j.is_discarded()) << out;
  ASSERT_EQ(j["datasets"].size(), 1u);
  const json& d = j["datasets"][0];
  EXPECT_EQ(d["name"], "mine");
  EXPECT_EQ(d["classes"], 2);
  EXPECT_NE(d["description"].get<std::string>().find("kitti-object folder " + dir.File("objs") + ", 2 scans"),
            std::string::npos)
      << d["description"];
  EXPECT_TRUE(d["methods"]["diffseq"].contains("iou"));
  const std::string bad = RunCommand(MapevalPath() + " dynamics --methods diffseq --set x=" + dir.File("objs") +
                                         ":kitti 2>&1",
                                     &status);
  EXPECT_NE(status, 0);
  EXPECT_NE(bad.find("--set x: unknown format"), std::string::npos) << bad;
  const std::string missing =
      RunCommand(MapevalPath() + " dynamics --methods diffseq --set y=" + dir.File("none") + ":kitti-object 2>&1", &status);
  EXPECT_NE(status, 0);
  EXPECT_NE(missing.find("--set y: " + dir.File("none") + " is not a folder"), std::string::npos) << missing;
}

// actuality on a drive given by folder (issue 21): the scene names it; a drive without labels is
// refused saying what is needed instead of failing to learn P0.
TEST(MapevalSmokeTest, ActualityTakesAScansDirAndSaysWhatAnUnlabelledOneLacks) {
  const mapserver::testdata::TempDir dir;
  const std::string tracking = mapserver::testdata::DataPath("kitti-tracking-0000");
  std::filesystem::create_directory_symlink(tracking, dir.File("my_drive"));
  int status = 0;
  const std::string out = RunCommand(
      MapevalPath() + " actuality --json --scans 10 --p0 0.5 --scans-dir " + dir.File("my_drive"), &status);
  ASSERT_EQ(status, 0) << out;
  const json j = json::parse(out.substr(out.find('{')), nullptr, false);
  ASSERT_FALSE(j.is_discarded()) << out;
  EXPECT_EQ(j["scene"]["name"].get<std::string>().rfind(dir.File("my_drive") + " ", 0), 0u) << j["scene"];
  EXPECT_EQ(j["scans_mapped"], 10);

  std::filesystem::create_directories(dir.File("unlabelled"));
  for (const char* part : {"pcd", "calib", "oxts_2011_09_26_drive_0005"}) {
    std::filesystem::create_directory_symlink(tracking + "/" + part, dir.File(std::string("unlabelled/") + part));
  }
  const std::string refused =
      RunCommand(MapevalPath() + " actuality --json --scans 5 --scans-dir " + dir.File("unlabelled") + " 2>&1", &status);
  EXPECT_NE(status, 0);
  EXPECT_NE(refused.find("--scans-dir: " + dir.File("unlabelled") + " has no labelled points"), std::string::npos)
      << refused;
}

// lidar-odometry on the real sets (issue 20), the tracking one under another name: every scan
// registers, and the relative error stays in the range measured when it was written (5.2 % against
// the OXTS poses; a diverged odometry is hundreds of %). The chained baseline is 2 % scale error
// by construction (SYNTHETIC drift).
TEST(MapevalSmokeTest, LidarOdometryFollowsTheRealScans) {
  const mapserver::testdata::TempDir dir;
  std::filesystem::create_directory_symlink(mapserver::testdata::DataPath("kitti-tracking-0000"), dir.File("drive"));
  int status = 0;
  const std::string out = RunCommand(MapevalPath() + " lidar-odometry --json --set mine=" + dir.File("drive") +
                                         ":kitti-tracking --set mini=" +
                                         mapserver::testdata::DataPath("kitti00-semantic-mini") + ":kitti-odometry",
                                     &status);
  ASSERT_EQ(status, 0) << out;
  const json j = json::parse(out, nullptr, false);
  ASSERT_FALSE(j.is_discarded()) << out;
  ASSERT_EQ(j["sets"].size(), 2u);
  const json& tracking = j["sets"][0];
  EXPECT_EQ(tracking["name"], "mine");
  EXPECT_EQ(tracking["dir"], dir.File("drive"));
  EXPECT_EQ(tracking["frames"], 100);
  EXPECT_GT(tracking["length_m"].get<double>(), 40.0);
  const json& lidar = tracking["lidar_odometry"];
  EXPECT_EQ(lidar["registration_failures"], 0);
  EXPECT_LT(lidar["translation_pct"].get<double>(), 10.0) << lidar.dump();
  EXPECT_LT(lidar["rotation_deg_per_m"].get<double>(), 0.1) << lidar.dump();
  EXPECT_NEAR(tracking["chained_with_synthetic_drift"]["translation_pct"].get<double>(), 2.0, 0.5);
  EXPECT_EQ(j["sets"][1]["frames"], 6);
  // The OXTS poses of the drive's first third move the sensor sideways (heading against course).
  EXPECT_GT(tracking["truth_lateral_motion"]["pairs_above_3_pct"].get<int>(), 10) << tracking.dump();

  // Scans 40..69 only: the odometry starts there, in that scan's frame.
  const std::string part = RunCommand(MapevalPath() + " lidar-odometry --json --first-scan 40 --num-scans 30 --set t=" +
                                          dir.File("drive") + ":kitti-tracking",
                                      &status);
  ASSERT_EQ(status, 0) << part;
  const json p = json::parse(part, nullptr, false);
  ASSERT_FALSE(p.is_discarded()) << part;
  EXPECT_EQ(p["sets"][0]["first_scan"], 40);
  EXPECT_EQ(p["sets"][0]["frames"], 30);
  EXPECT_LT(p["sets"][0]["length_m"].get<double>(), tracking["length_m"].get<double>() / 2);
  EXPECT_EQ(p["sets"][0]["lidar_odometry"]["registration_failures"], 0);
  const std::string beyond = RunCommand(MapevalPath() + " lidar-odometry --first-scan 99 --set t=" +
                                            dir.File("drive") + ":kitti-tracking 2>&1",
                                        &status);
  EXPECT_NE(status, 0);
  EXPECT_NE(beyond.find("--first-scan 99"), std::string::npos) << beyond;
  const std::string bad = RunCommand(MapevalPath() + " lidar-odometry --set x=" + dir.File("none") + ":kitti-tracking 2>&1", &status);
  EXPECT_NE(status, 0);
  EXPECT_NE(bad.find("--set x: " + dir.File("none") + " is not a folder"), std::string::npos) << bad;
}

// localize on the first 30 real frames of kitti-tracking-0000 (issue 20): with the map from every
// other frame and odometry with SYNTHETIC drift, every frame after the first is registered, the
// error stays in the range measured when it was written (0.05 m mean on the whole set; the
// odometry alone drifts to decimetres), and starts with no prior converge without a false one.
TEST(MapevalSmokeTest, LocalizeTracksAndFindsTheRealScansInTheirMap) {
  int status = 0;
  const std::string out =
      RunCommand(MapevalPath() + " localize --json --estimator all-static --max-frames 30 --starts 2 "
                                 "--max-start-frames 8 --set t=" +
                     mapserver::testdata::DataPath("kitti-tracking-0000") + ":kitti-tracking",
                 &status);
  ASSERT_EQ(status, 0) << out;
  const json j = json::parse(out, nullptr, false);
  ASSERT_FALSE(j.is_discarded()) << out;
  ASSERT_EQ(j["sets"].size(), 1u);
  const json& set = j["sets"][0];
  EXPECT_EQ(set["frames"], 30);
  EXPECT_EQ(set["map"]["frames"], 15);
  const json& tracking = set["tracking"];
  EXPECT_EQ(tracking["sources"].value("registered", 0), 29) << tracking["sources"].dump();
  EXPECT_LT(tracking["translation_error_m"]["mean"].get<double>(), 0.2) << tracking.dump();
  EXPECT_LT(tracking["yaw_error_deg"]["p95"].get<double>(), 0.5);
  EXPECT_GT(tracking["odometry_alone"]["translation_error_m"]["max"].get<double>(),
            tracking["translation_error_m"]["max"].get<double>());
  ASSERT_EQ(set["starts"].size(), 2u);
  for (const json& start : set["starts"]) {
    EXPECT_EQ(start["runs"], 2);
    EXPECT_EQ(start["converged"], 2) << start.dump();
    EXPECT_EQ(start["false_convergences"], 0) << start.dump();
  }
  const std::string bad = RunCommand(MapevalPath() + " localize --set x=/nonexistent:kitti-tracking 2>&1", &status);
  EXPECT_NE(status, 0);
  EXPECT_NE(bad.find("--set x: /nonexistent is not a folder"), std::string::npos) << bad;
}

}  // namespace
