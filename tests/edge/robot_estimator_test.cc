// The server's estimators in the robot's process (edge/robot_estimator.h), on real
// kitti-tracking-0000 scans.
#include "edge/robot_estimator.h"

#include <gtest/gtest.h>

#include "readers/labelled_scans.h"
#include "server/core/dynamics/estimators.h"
#include "tests/testdata/testdata.h"

namespace mapserver::edge {
namespace {

TEST(RobotEstimatorTest, FillsTheEstimatorsProbabilitiesAndNamesThem) {
  readers::KittiLoadOptions o;
  o.first_scan = 70;
  o.num_scans = 3;
  o.remove_ground = false;
  auto scans = readers::LoadKittiTracking(testdata::DataPath("kitti-tracking-0000"), o);
  ASSERT_TRUE(scans.ok()) << scans.status().ToString();
  auto hook = MakeRobotEstimator({dynamics::kDiffSeqEstimator, "", {}});
  ASSERT_TRUE(hook.ok()) << hook.status().ToString();
  dynamics::DynamicsConfig config;
  config.estimator = dynamics::kDiffSeqEstimator;
  auto reference = dynamics::MakeDynamicsEstimator(config);
  ASSERT_TRUE(reference.ok());
  size_t moving = 0;
  for (const readers::LabelledScan& scan : *scans) {
    client::IngestFrame frame;
    frame.scan.points_sensor = scan.points_sensor;
    frame.scan.timestamp_s = scan.timestamp_s;
    frame.T_map_sensor = scan.T_map_sensor;
    ASSERT_TRUE((*hook)(frame).ok());
    EXPECT_EQ(frame.probabilities_source, std::string(dynamics::kDiffSeqEstimator) + " on the robot");
    auto expected = (*reference)->Estimate({scan.points_sensor, scan.T_map_sensor, true, scan.timestamp_s});
    ASSERT_TRUE(expected.ok());
    ASSERT_EQ(frame.probabilities.size(), expected->size());
    for (size_t i = 0; i < expected->size(); ++i) {
      ASSERT_EQ(frame.probabilities[i].p_moving, (*expected)[i].p_moving) << i;
      ASSERT_EQ(frame.probabilities[i].p_static, (*expected)[i].p_static) << i;
      moving += (*expected)[i].p_moving > 0.5f;
    }
  }
  EXPECT_GT(moving, 100u);  // the motion prior saw the scans in order, with their poses
}

TEST(RobotEstimatorTest, AnUnknownEstimatorIsRefusedNamingIt) {
  auto hook = MakeRobotEstimator({"no-such-estimator", "", {}});
  ASSERT_FALSE(hook.ok());
  EXPECT_NE(hook.status().message().find("no-such-estimator"), std::string::npos) << hook.status().message();
}

}  // namespace
}  // namespace mapserver::edge
