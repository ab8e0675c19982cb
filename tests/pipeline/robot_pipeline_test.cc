#include "server/pipeline/robot_pipeline.h"

#include <gtest/gtest.h>

#include "readers/labelled_scans.h"
#include "tests/pipeline/tracking_scans.h"
#include "tests/testdata/testdata.h"

namespace mapserver::pipeline {
namespace {

IngestFrame FrameOf(const readers::LabelledScan& s, uint64_t seq, bool with_pose, const Transform3d& T_base_sensor) {
  IngestFrame f;
  f.seq = seq;
  f.timestamp_s = s.timestamp_s;
  f.points_sensor = s.points_sensor;
  f.T_base_sensor = T_base_sensor;
  // Odometry that is exact: the base pose in an odometry frame rotated and shifted from the map.
  Transform3d T_odom_map = Transform3d::Identity();
  T_odom_map.linear() = Eigen::AngleAxisd(0.7, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  T_odom_map.translation() = Eigen::Vector3d(5, -3, 0.2);
  f.T_odom_base = T_odom_map * s.T_map_sensor * T_base_sensor.inverse();
  if (with_pose) f.T_map_sensor = s.T_map_sensor;
  return f;
}

TEST(PoseTrackerTest, ProvidedPosesThenExactOdometryKeepsThePose) {
  auto scans = TrackingScans(0, 8);
  ASSERT_TRUE(scans.ok());
  Transform3d T_base_sensor = Transform3d::Identity();
  T_base_sensor.translation() = Eigen::Vector3d(0.8, 0, 1.7);
  PoseTracker tracker;
  for (size_t k = 0; k < scans->size(); ++k) {
    const bool provided = k < 3;
    const StatusOr<FramePose> resolved = tracker.Resolve(FrameOf((*scans)[k], k + 1, provided, T_base_sensor));
    ASSERT_TRUE(resolved.ok());
    const FramePose& p = *resolved;
    EXPECT_EQ(p.source, provided ? PoseSource::kProvided : PoseSource::kOdometry);
    // KITTI calibration rotations are not exactly orthonormal (rounded in the file), so the
    // isometry inverse is exact only to ~1e-6.
    EXPECT_LT((p.T_map_sensor.matrix() - (*scans)[k].T_map_sensor.matrix()).cwiseAbs().maxCoeff(), 1e-5) << "frame " << k;
  }
}

TEST(PoseTrackerTest, WithoutAnyPoseTheMapIsTheOdometryFrame) {
  PoseTracker tracker;
  IngestFrame f;
  f.T_odom_base.translation() = Eigen::Vector3d(3, 4, 0);
  f.T_base_sensor.translation() = Eigen::Vector3d(0, 0, 2);
  const StatusOr<FramePose> resolved = tracker.Resolve(f);
  ASSERT_TRUE(resolved.ok());
  const FramePose& p = *resolved;
  EXPECT_EQ(p.source, PoseSource::kOdometry);
  EXPECT_TRUE(p.T_map_sensor.translation().isApprox(Eigen::Vector3d(3, 4, 2)));
}

// The pipeline's map equals integrating the same frames directly with the same estimator.
TEST(RobotPipelineTest, IntegratesLikeTheEngineWithTheConfiguredEstimator) {
  auto scans = TrackingScans(70, 5);
  ASSERT_TRUE(scans.ok());
  dynamics::DynamicsConfig dyn;
  dyn.estimator = dynamics::kDiffSeqEstimator;
  auto robot = RobotPipeline::Create("r1", dyn);
  ASSERT_TRUE(robot.ok());
  auto reference_estimator = dynamics::MakeDynamicsEstimator(dyn);
  ASSERT_TRUE(reference_estimator.ok());
  auto map = mapping::MultiClassMap::Create(mapping::MapConfig{});
  auto reference = mapping::MultiClassMap::Create(mapping::MapConfig{});
  ASSERT_TRUE(map.ok() && reference.ok());
  size_t moving_points = 0;
  for (size_t k = 0; k < scans->size(); ++k) {
    const readers::LabelledScan& s = (*scans)[k];
    auto result = (*robot)->Process(FrameOf(s, k + 1, true, Transform3d::Identity()), **map);
    ASSERT_TRUE(result.ok()) << result.status().message();
    EXPECT_EQ(result->integration.scan, k + 1);
    auto probs = (*reference_estimator)->Estimate({s.points_sensor, s.T_map_sensor, true, s.timestamp_s});
    ASSERT_TRUE(probs.ok());
    for (const DynamicProbabilities& p : *probs) moving_points += p.p_moving > 0.5f;
    (*reference)->Integrate({s.points_sensor, *probs, s.T_map_sensor});
  }
  EXPECT_GT(moving_points, 100u);  // the estimator did contribute
  const Eigen::AlignedBox3d everything(Eigen::Vector3d::Constant(-1e4), Eigen::Vector3d::Constant(1e4));
  mapping::RegionFilter all;
  all.min_reflectance = -1.f;
  const std::vector<mapping::CellReading> cells = (*reference)->ReadRegion(everything, all);
  for (const mapping::CellReading& c : cells) {
    const auto got = (*map)->ReadCell(c.cell);
    ASSERT_TRUE(got.has_value());
    ASSERT_EQ(got->reflectance, c.estimate.reflectance);
    ASSERT_EQ(got->types.p_moving, c.estimate.types.p_moving);
  }
  EXPECT_EQ((*map)->Stats().known_cells, cells.size());
  EXPECT_GT(cells.size(), 100000u);
}

// With map evidence, each frame is fused with the map of the frames before it, then integrated:
// the map equals doing exactly that by hand, differs from the map without the fusion, and the
// frames name the fusion in their source.
TEST(RobotPipelineTest, MapEvidenceFusesEachFrameWithTheMapOfTheFramesBeforeIt) {
  auto scans = TrackingScans(70, 4);
  ASSERT_TRUE(scans.ok());
  dynamics::DynamicsConfig dyn;
  dyn.estimator = dynamics::kDiffSeqEstimator;
  // Synthetic weights, strong enough to change decisions: moving where free space was seen,
  // movable where the map's cells are movable.
  auto model = std::make_shared<mapping::MapEvidenceModel>();
  model->weights[1][mapping::kFreeSeen] = 2.f;
  model->weights[0][mapping::kRichMovable] = 3.f;
  model->weights[0][mapping::kRichMiss] = 2.f;
  auto robot = RobotPipeline::Create("r1", dyn, {}, model);
  auto reference_estimator = dynamics::MakeDynamicsEstimator(dyn);
  auto plain_estimator = dynamics::MakeDynamicsEstimator(dyn);
  ASSERT_TRUE(robot.ok() && reference_estimator.ok() && plain_estimator.ok());
  auto map = mapping::MultiClassMap::Create(mapping::MapConfig{});
  auto reference = mapping::MultiClassMap::Create(mapping::MapConfig{});
  auto plain = mapping::MultiClassMap::Create(mapping::MapConfig{});
  ASSERT_TRUE(map.ok() && reference.ok() && plain.ok());
  size_t changed_points = 0;
  for (size_t k = 0; k < scans->size(); ++k) {
    const readers::LabelledScan& s = (*scans)[k];
    auto result = (*robot)->Process(FrameOf(s, k + 1, true, Transform3d::Identity()), **map);
    ASSERT_TRUE(result.ok()) << result.status().message();
    EXPECT_EQ(result->probabilities_source, (*reference_estimator)->Name() + "+map");
    auto probs = (*reference_estimator)->Estimate({s.points_sensor, s.T_map_sensor, true, s.timestamp_s});
    ASSERT_TRUE(probs.ok());
    (*plain)->Integrate({s.points_sensor, *probs, s.T_map_sensor});
    if (k > 0) {
      const auto evidence = mapping::ReadMapEvidence(**reference, s.points_sensor, s.T_map_sensor);
      std::vector<DynamicProbabilities> fused = *probs;
      mapping::FuseMapEvidence(*model, evidence, fused);
      for (size_t p = 0; p < fused.size(); ++p) changed_points += fused[p].MostLikely() != (*probs)[p].MostLikely();
      *probs = std::move(fused);
    }
    (*reference)->Integrate({s.points_sensor, *probs, s.T_map_sensor});
  }
  EXPECT_GT(changed_points, 50u);  // 115 with these weights; 0 without the fusion
  const Eigen::AlignedBox3d everything(Eigen::Vector3d::Constant(-1e4), Eigen::Vector3d::Constant(1e4));
  mapping::RegionFilter all;
  all.min_reflectance = -1.f;
  const std::vector<mapping::CellReading> cells = (*reference)->ReadRegion(everything, all);
  size_t differ_from_plain = 0;
  for (const mapping::CellReading& c : cells) {
    const auto got = (*map)->ReadCell(c.cell);
    ASSERT_TRUE(got.has_value());
    ASSERT_EQ(got->types.p_movable, c.estimate.types.p_movable);
    ASSERT_EQ(got->types.p_moving, c.estimate.types.p_moving);
    const auto without = (*plain)->ReadCell(c.cell);
    ASSERT_TRUE(without.has_value());
    differ_from_plain += without->types.p_movable != c.estimate.types.p_movable;
  }
  EXPECT_EQ((*map)->Stats().known_cells, cells.size());
  EXPECT_GT(differ_from_plain, 100u);
}

// A frame estimated on the robot: its probabilities go into the map as they came, the server's
// estimator is skipped, and the result names the robot's source; a frame without them names the
// server estimator.
TEST(RobotPipelineTest, RobotProbabilitiesSkipTheServerEstimatorAndNameTheirSource) {
  auto scans = TrackingScans(70, 2);
  ASSERT_TRUE(scans.ok());
  dynamics::DynamicsConfig dyn;
  dyn.estimator = dynamics::kDiffSeqEstimator;
  auto robot = RobotPipeline::Create("r1", dyn);
  ASSERT_TRUE(robot.ok());
  IngestFrame edge = FrameOf((*scans)[0], 1, true, Transform3d::Identity());
  edge.probabilities.assign(edge.points_sensor.size(), DynamicProbabilities::Certain(DynamicType::kMovable));
  edge.probabilities[0] = DynamicProbabilities::Certain(DynamicType::kMoving);
  edge.probabilities_source = "edge-test";
  auto prepared = (*robot)->Prepare(edge);
  ASSERT_TRUE(prepared.ok()) << prepared.status().ToString();
  EXPECT_EQ(prepared->result.probabilities_source, "robot:edge-test");
  ASSERT_EQ(prepared->probabilities.size(), edge.points_sensor.size());
  EXPECT_EQ(prepared->probabilities[0].p_moving, 1.f);
  EXPECT_EQ(prepared->probabilities[1].p_movable, 1.f);
  EXPECT_EQ(prepared->result.dynamics_times.total_ms(), 0.0);  // no estimator ran

  auto served = (*robot)->Prepare(FrameOf((*scans)[1], 2, true, Transform3d::Identity()));
  ASSERT_TRUE(served.ok());
  EXPECT_EQ(served->result.probabilities_source, (*dynamics::MakeDynamicsEstimator(dyn))->Name());
  EXPECT_NE(served->result.probabilities_source.rfind("robot:", 0), 0u);
  // The robot's record of who labelled which frames.
  const std::vector<SourceRun> runs = {{"robot:edge-test", 1, 1, 1}, {served->result.probabilities_source, 2, 2, 1}};
  EXPECT_EQ((*robot)->State().sources, runs);
}

TEST(SourceRunsTest, ARunGrowsWhileItsSourceLastsAndOnlyTheNewestAreKept) {
  std::vector<SourceRun> runs;
  AddToSourceRuns("cnn", 1, &runs);
  AddToSourceRuns("cnn", 2, &runs);
  AddToSourceRuns("cnn", 5, &runs);  // seqs 3 and 4 were rejected: no probabilities
  AddToSourceRuns("robot:cnn", 6, &runs);
  AddToSourceRuns("cnn", 7, &runs);
  const std::vector<SourceRun> expected = {{"cnn", 1, 5, 3}, {"robot:cnn", 6, 6, 1}, {"cnn", 7, 7, 1}};
  EXPECT_EQ(runs, expected);
  for (uint64_t seq = 8; seq < 8 + 2 * kMaxSourceRuns; ++seq) AddToSourceRuns(seq % 2 ? "a" : "b", seq, &runs);
  ASSERT_EQ(runs.size(), kMaxSourceRuns);
  EXPECT_EQ(runs.back().last_seq, 8 + 2 * kMaxSourceRuns - 1);
  EXPECT_EQ(runs.front().first_seq, 8 + kMaxSourceRuns);
}

}  // namespace
}  // namespace mapserver::pipeline

namespace mapserver::pipeline {
namespace {

// Exact recovery's building block: a pipeline restored from another's encoded State() (its
// motion prior's references, its pose tracker) estimates the next real frames bit for bit as the
// original does, while a fresh pipeline (the history lost, as a restart without it) does not.
TEST(RobotPipelineTest, ARestoredStateEstimatesTheNextFramesExactlyAsTheOriginal) {
  auto scans = TrackingScans(40, 10);
  ASSERT_TRUE(scans.ok());
  dynamics::DynamicsConfig dyn;
  dyn.estimator = dynamics::kDiffSeqEstimator;  // the motion prior alone: cheap, history-bound
  auto original = RobotPipeline::Create("r1", dyn);
  ASSERT_TRUE(original.ok());
  for (size_t k = 0; k < 6; ++k) {
    ASSERT_TRUE((*original)->Prepare(FrameOf((*scans)[k], k + 1, k < 4, Transform3d::Identity())).ok());
  }
  const PipelineState state = (*original)->State();
  ASSERT_NE(state.history.previous, nullptr);
  ASSERT_FALSE(state.history.keyframes.empty());
  ASSERT_TRUE(state.poses.last.has_value());
  const std::string bytes = EncodePipelineState(state);
  auto decoded = DecodePipelineState(bytes);
  ASSERT_TRUE(decoded.ok()) << decoded.status().ToString();
  EXPECT_EQ(decoded->history, state.history);
  EXPECT_EQ(decoded->poses.T_map_odom.matrix(), state.poses.T_map_odom.matrix());
  EXPECT_EQ(decoded->poses.had_map_pose, state.poses.had_map_pose);
  EXPECT_EQ(decoded->poses.last->T_map_sensor.matrix(), state.poses.last->T_map_sensor.matrix());
  EXPECT_EQ(EncodePipelineState(*decoded), bytes);
  ASSERT_EQ(state.sources.size(), 1u);  // 6 frames of the server's estimator
  EXPECT_EQ(state.sources[0].frames, 6u);
  EXPECT_EQ(decoded->sources, state.sources);

  auto restored = RobotPipeline::Create("r1", dyn);
  auto fresh = RobotPipeline::Create("r1", dyn);
  ASSERT_TRUE(restored.ok() && fresh.ok());
  (*restored)->Restore(std::move(*decoded));
  size_t fresh_differs = 0;
  for (size_t k = 6; k < scans->size(); ++k) {
    const IngestFrame frame = FrameOf((*scans)[k], k + 1, false, Transform3d::Identity());  // odometry poses
    auto a = (*original)->Prepare(frame);
    auto b = (*restored)->Prepare(frame);
    auto c = (*fresh)->Prepare(frame);
    ASSERT_TRUE(a.ok() && b.ok() && c.ok());
    EXPECT_EQ(b->result.pose.T_map_sensor.matrix(), a->result.pose.T_map_sensor.matrix()) << "frame " << k;
    ASSERT_EQ(b->probabilities.size(), a->probabilities.size());
    for (size_t i = 0; i < a->probabilities.size(); ++i) {
      ASSERT_EQ(b->probabilities[i].p_moving, a->probabilities[i].p_moving) << "frame " << k << " point " << i;
    }
    for (size_t i = 0; i < a->probabilities.size(); ++i) {
      fresh_differs += c->probabilities[i].p_moving != a->probabilities[i].p_moving;
    }
  }
  EXPECT_GT(fresh_differs, 1000u);  // the history matters: without it the estimates differ
}

TEST(RobotPipelineTest, AMalformedStateIsDataLossNotACrash) {
  EXPECT_EQ(DecodePipelineState("").status().code(), StatusCode::kDataLoss);
  EXPECT_EQ(DecodePipelineState("PS1\x05").status().code(), StatusCode::kDataLoss);
  PipelineState state;
  std::string bytes = EncodePipelineState(state);
  EXPECT_TRUE(DecodePipelineState(bytes).ok());
  EXPECT_EQ(DecodePipelineState(bytes + "x").status().code(), StatusCode::kDataLoss);
  EXPECT_EQ(DecodePipelineState(bytes.substr(0, bytes.size() - 1)).status().code(), StatusCode::kDataLoss);
  EXPECT_EQ(dynamics::DecodeEstimatorHistory("EH1").status().code(), StatusCode::kDataLoss);
  // States of the versions before the relocalization's state (PS2: without the 32 bytes of
  // a state with no candidate at the end) and before the source runs (PS1: nor the run count)
  // still decode.
  std::string before_relocalization = bytes.substr(0, bytes.size() - 32);
  before_relocalization[2] = '2';
  auto ps2 = DecodePipelineState(before_relocalization);
  ASSERT_TRUE(ps2.ok()) << ps2.status().ToString();
  EXPECT_FALSE(ps2->poses.searched);
  std::string before_runs = bytes.substr(0, bytes.size() - 40);
  before_runs[2] = '1';
  auto old = DecodePipelineState(before_runs);
  ASSERT_TRUE(old.ok()) << old.status().ToString();
  EXPECT_TRUE(old->sources.empty());
  // Runs that cannot be: no frames, more frames than seqs, first after last, too many.
  for (const SourceRun& bad : {SourceRun{"cnn", 1, 2, 0}, SourceRun{"cnn", 1, 2, 3}, SourceRun{"cnn", 3, 2, 1}}) {
    PipelineState with_run;
    with_run.sources = {bad};
    EXPECT_EQ(DecodePipelineState(EncodePipelineState(with_run)).status().code(), StatusCode::kDataLoss)
        << bad.first_seq << ".." << bad.last_seq << " " << bad.frames;
  }
  PipelineState too_many;
  too_many.sources.assign(kMaxSourceRuns + 1, SourceRun{"cnn", 1, 1, 1});
  EXPECT_EQ(DecodePipelineState(EncodePipelineState(too_many)).status().code(), StatusCode::kDataLoss);
}

}  // namespace
}  // namespace mapserver::pipeline
