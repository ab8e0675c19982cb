// Runs build/bin/train_road_classifier (MAPSERVER_BIN_DIR) on the real kitti00-semantic-mini
// frames with a tiny booster into a temporary folder and loads what it wrote.
#include <gtest/gtest.h>

#include <cstdlib>
#include <filesystem>
#include <string>

#include "server/core/localization/road_classifier.h"
#include "tests/testdata/testdata.h"

namespace mapserver::localization {
namespace {

std::string ToolPath() {
  const char* dir = std::getenv("MAPSERVER_BIN_DIR");
  return std::string(dir != nullptr && *dir != '\0' ? dir : MAPSERVER_DEFAULT_BIN_DIR) + "/train_road_classifier";
}

TEST(TrainRoadClassifierSmokeTest, TinyBoosterTrainsEvaluatesAndWritesALoadableModel) {
  testdata::TempDir dir;
  const std::string out = dir.File("road.yml.gz");
  const std::string cmd = ToolPath() + " --data " + testdata::DataPath("kitti00-semantic-mini") +
                          " --train-frames 0 --test-frames 2 --weak-count 5 --depth 2 --cross-validate --out " + out +
                          " 2>&1";
  int status = 0;
  const std::string log = testdata::RunShellCommand(cmd, &status);
  ASSERT_EQ(status, 0) << log;
  EXPECT_NE(log.find("held-out frame 2: cells"), std::string::npos) << log;
  EXPECT_NE(log.find("IoU road"), std::string::npos) << log;
  EXPECT_NE(log.find("cross-validation pooled over 2 folds"), std::string::npos) << log;
  ASSERT_TRUE(std::filesystem::exists(out)) << log;
  auto model = RoadClassifier::Load(out);
  ASSERT_TRUE(model.ok()) << model.status().ToString();
  EXPECT_EQ(model->weak_count(), 5);
}

TEST(TrainRoadClassifierSmokeTest, BadOptionsFailWithAMessage) {
  int status = 0;
  std::string log = testdata::RunShellCommand(ToolPath() + " --train-frames 0 --test-frames 0 2>&1", &status);
  EXPECT_NE(status, 0);
  EXPECT_NE(log.find("--test-frames"), std::string::npos) << log;
  log = testdata::RunShellCommand(ToolPath() + " --weak-count 0 2>&1", &status);
  EXPECT_NE(status, 0);
  EXPECT_NE(log.find("weak_count"), std::string::npos) << log;
  log = testdata::RunShellCommand(ToolPath() + " --data /nonexistent-folder 2>&1", &status);
  EXPECT_NE(status, 0);
  EXPECT_NE(log.find("--data: Directory does not exist: /nonexistent-folder"), std::string::npos) << log;
}

}  // namespace
}  // namespace mapserver::localization
