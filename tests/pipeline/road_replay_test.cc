// Recovery of a robot localized on the road network (thesis ch. 3): the particle filter's
// particles are not part of a robot's checkpoint, so a robot restored from one starts a new
// filter, and the frames a restart replays after the checkpoint would get other poses than they
// had (and make another map). The filter's answer of each frame is kept beside it in the scan
// log (MapAnswers::localized), and a replay takes it. Real data: the six kitti00-semantic-mini
// scans (the first frames of raw drive 2011_10_03_0027) with their real GNSS fixes (its OXTS
// records) on the real Karlsruhe OSM extract, odometry from poses.txt, the committed road model.
#include <gtest/gtest.h>

#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "client/replay_source.h"
#include "readers/kitti_oxts.h"
#include "server/core/localization/osm_map.h"
#include "server/core/localization/road_classifier.h"
#include "server/pipeline/robot_pipeline.h"
#include "tests/testdata/testdata.h"

namespace mapserver::pipeline {
namespace {

dynamics::DynamicsConfig AllStatic() {
  dynamics::DynamicsConfig c;
  c.estimator = dynamics::kAllStaticEstimator;
  return c;
}

TEST(RoadReplayTest, ARestoredRobotReplaysTheRoadFiltersPosesFromTheKeptAnswers) {
  auto oxts = readers::ReadKittiOxtsDir(testdata::DataPath("gps/kitti_raw_oxts/2011_10_03_drive_0027_oxts"));
  ASSERT_TRUE(oxts.ok()) << oxts.status().ToString();
  const localization::GeoPoint origin{(*oxts)[0].lat_deg, (*oxts)[0].lon_deg, (*oxts)[0].alt_m};
  auto osm = localization::LoadOsmMap(testdata::DataPath("osm/OSM_2011_09_30_drive_0028_small.xml"), origin);
  ASSERT_TRUE(osm.ok()) << osm.status().ToString();
  auto classifier = localization::RoadClassifier::Load(std::string(MAPSERVER_MODEL_DIR) + "/road/road_boost.yml.gz");
  ASSERT_TRUE(classifier.ok()) << classifier.status().ToString();
  RoadLocalization roads;
  roads.field = osm->localization_field;
  roads.classifier = std::make_shared<const localization::RoadClassifier>(std::move(*classifier));
  roads.projection = osm->projection;
  auto source = client::OpenReplaySource(testdata::DataPath("kitti00-semantic-mini"), client::ReplayPoses::kOdometry);
  ASSERT_TRUE(source.ok()) << source.status().ToString();
  std::vector<IngestFrame> frames;
  for (size_t i = 0; i < (*source)->size(); ++i) {
    auto read = (*source)->Read(i);
    ASSERT_TRUE(read.ok()) << read.status().ToString();
    IngestFrame f;
    f.seq = i + 1;
    f.timestamp_s = read->scan.timestamp_s;
    f.points_sensor = read->scan.points_sensor;
    f.T_odom_base = read->T_odom_base;
    f.T_base_sensor = read->T_base_sensor;
    f.gnss = GnssFix{(*oxts)[i].lat_deg, (*oxts)[i].lon_deg, (*oxts)[i].alt_m, 2.0};
    frames.push_back(std::move(f));
  }
  ASSERT_EQ(frames.size(), 6u);

  auto first = RobotPipeline::Create("car", AllStatic(), roads);
  ASSERT_TRUE(first.ok());
  constexpr size_t kCheckpointAfter = 2;
  std::optional<PipelineState> checkpoint;
  std::vector<FramePose> poses;
  std::vector<MapAnswers> answers;
  for (size_t i = 0; i < frames.size(); ++i) {
    auto prepared = (*first)->Prepare(frames[i]);
    ASSERT_TRUE(prepared.ok()) << prepared.status().ToString();
    EXPECT_EQ(prepared->result.pose.source, PoseSource::kLocalized) << i;
    ASSERT_TRUE(prepared->map_answers_to_keep.has_value()) << i;
    ASSERT_TRUE(prepared->map_answers_to_keep->localized.has_value()) << i;
    auto decoded = DecodeMapAnswers(EncodeMapAnswers(*prepared->map_answers_to_keep));
    ASSERT_TRUE(decoded.ok()) << decoded.status().ToString();
    EXPECT_TRUE(*decoded == *prepared->map_answers_to_keep) << i;
    poses.push_back(prepared->result.pose);
    answers.push_back(std::move(*decoded));
    if (i == kCheckpointAfter) checkpoint = (*first)->State();
  }
  ASSERT_TRUE(checkpoint.has_value());

  auto with_answers = RobotPipeline::Create("car", AllStatic(), roads);
  auto without = RobotPipeline::Create("car", AllStatic(), roads);
  ASSERT_TRUE(with_answers.ok() && without.ok());
  (*with_answers)->Restore(*checkpoint);
  (*without)->Restore(*checkpoint);
  size_t differ_without = 0;
  for (size_t i = kCheckpointAfter + 1; i < frames.size(); ++i) {
    auto replayed = (*with_answers)->Prepare(frames[i], &answers[i]);
    auto fresh = (*without)->Prepare(frames[i]);
    ASSERT_TRUE(replayed.ok() && fresh.ok());
    EXPECT_FALSE(replayed->map_answers_to_keep.has_value()) << i;  // the filter was not run
    const FramePose& p = replayed->result.pose;
    EXPECT_EQ(p.source, PoseSource::kLocalized) << i;
    EXPECT_EQ(p.converged, poses[i].converged) << i;
    EXPECT_TRUE(p.T_map_sensor.matrix() == poses[i].T_map_sensor.matrix()) << i;
    EXPECT_TRUE(p.covariance_x_y_yaw == poses[i].covariance_x_y_yaw) << i;
    differ_without += !fresh->result.pose.T_map_sensor.isApprox(poses[i].T_map_sensor, 1e-6);
  }
  // The new filter of a robot restored without the answers gives other poses.
  EXPECT_GT(differ_without, 0u);
}

}  // namespace
}  // namespace mapserver::pipeline
