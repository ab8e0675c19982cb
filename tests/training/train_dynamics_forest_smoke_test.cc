// Runs build/bin/train_dynamics_forest (MAPSERVER_BIN_DIR) on 2 real scans with 3 trees into a
// temporary folder and loads what it wrote.
#include <gtest/gtest.h>

#include <array>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <string>
#include <utility>

#include "server/core/dynamics/point_classifier.h"
#include "tests/testdata/testdata.h"

namespace mapserver::dynamics {
namespace {

std::string ToolPath(const std::string& tool = "train_dynamics_forest") {
  const char* dir = std::getenv("MAPSERVER_BIN_DIR");
  return std::string(dir != nullptr && *dir != '\0' ? dir : MAPSERVER_DEFAULT_BIN_DIR) + "/" + tool;
}

std::string RunCommand(const std::string& command, int* status) {
  return testdata::RunShellCommand(command, status);
}

TEST(TrainDynamicsForestSmokeTest, TwoScansThreeTreesWriteLoadableModels) {
  testdata::TempDir dir;
  const std::string cmd = ToolPath() + " --data " + testdata::DataPath("kitti-tracking-0000") +
                          " --first-scan 0 --num-scans 2 --trees 3 --depth 8 --samples-per-class 2000 --out " +
                          dir.path() + " 2>&1";
  int status = 0;
  const std::string log = RunCommand(cmd, &status);
  ASSERT_EQ(status, 0) << log;
  EXPECT_NE(log.find("training-set accuracy"), std::string::npos) << log;
  EXPECT_NE(log.find("rows per class"), std::string::npos) << log;
  for (const int classes : {2, 3}) {
    const std::string path = dir.File("forest_" + std::to_string(classes) + "class.yml.gz");
    ASSERT_TRUE(std::filesystem::exists(path)) << path << "\n" << log;
    auto model = PointClassifier::Load(path);
    ASSERT_TRUE(model.ok()) << model.status().ToString();
    EXPECT_EQ(model->kind(), ClassifierKind::kRandomForest);
    EXPECT_EQ(model->num_classes(), classes);
    EXPECT_EQ(model->dims(), classes == 2 ? 34 : 35);
  }
}

TEST(TrainDynamicsForestSmokeTest, ABadOptionFailsWithAMessage) {
  testdata::TempDir dir;
  int status = 0;
  const std::string log = RunCommand(ToolPath() + " --kind tree --num-scans 1 --out " + dir.path() + " 2>&1", &status);
  EXPECT_NE(status, 0);
  EXPECT_NE(log.find("kind"), std::string::npos) << log;
}

// Every training tool's input folder is checked before anything runs (issue 21): a missing one is
// an error naming its flag; the road classifier also names the layout it expects.
TEST(TrainDynamicsForestSmokeTest, AMissingInputFolderIsAnErrorNamingItsFlag) {
  testdata::TempDir dir;
  const std::string missing = dir.File("no_such_folder");
  const std::pair<const char*, const char*> cases[] = {
      {"train_dynamics_forest", "--data"},         {"train_dynamics_forest", "--semantic-kitti"},
      {"train_road_classifier", "--data"},         {"train_map_evidence", "--data-dir"},
      {"train_map_evidence", "--model-dir"},       {"derive_map_labels", "--data-dir"},
      {"export_cnn_dataset", "--kitti-tracking"},  {"export_cnn_dataset", "--semantic-kitti"}};
  for (const auto& [tool, flag] : cases) {
    int status = 0;
    const std::string log =
        RunCommand(ToolPath(tool) + " " + flag + " " + missing + " --out " + dir.File("out") + " 2>&1", &status);
    EXPECT_NE(status, 0) << tool << " " << flag;
    EXPECT_NE(log.find(std::string(flag) + ": Directory does not exist: " + missing), std::string::npos)
        << tool << " " << flag << ": " << log;
  }
  std::filesystem::create_directories(dir.File("empty"));
  int status = 0;
  const std::string log = RunCommand(ToolPath("train_road_classifier") + " --data " + dir.File("empty") + " 2>&1", &status);
  EXPECT_NE(status, 0);
  EXPECT_NE(log.find("--data " + dir.File("empty") + ": expected a SemanticKITTI sequence folder with velodyne/ and labels/"),
            std::string::npos)
      << log;
}

}  // namespace
}  // namespace mapserver::dynamics
