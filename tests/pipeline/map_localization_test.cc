// Localization in the map's own static cells (PoseTracker with MapLocalization, issue 20) on real
// kitti-tracking-0000 scans: a map from frames with their OXTS poses, then robots without poses
// and with odometry that drifts (SYNTHETIC drift): one that gave a pose before and is tracked,
// one with no prior that is searched for and not integrated before it is confirmed, one on an
// empty map that maps in its odometry frame and is then tracked in it; and sweep compensation.
#include <gtest/gtest.h>

#include <atomic>
#include <cmath>
#include <cstdio>
#include <memory>
#include <random>

#include "readers/labelled_scans.h"
#include "server/core/mapping/multi_class_map.h"
#include "server/pipeline/map_static_view.h"
#include "server/pipeline/robot_pipeline.h"
#include "tests/pipeline/tracking_scans.h"
#include "tests/testdata/testdata.h"

namespace mapserver::pipeline {
namespace {

// The frames' odometry: the true motion with its translation 3 % long and 2 deg of yaw per
// 100 m added (SYNTHETIC drift), from the first frame's true pose.
std::vector<Transform3d> DriftingOdometry(const std::vector<readers::LabelledScan>& scans) {
  std::vector<Transform3d> out = {scans[0].T_map_sensor};
  for (size_t i = 1; i < scans.size(); ++i) {
    Transform3d motion = scans[i - 1].T_map_sensor.inverse() * scans[i].T_map_sensor;
    const double step_m = motion.translation().norm();
    motion.translation() *= 1.03;
    motion.linear() = Eigen::AngleAxisd(2.0 * step_m / 100.0 * M_PI / 180.0, Eigen::Vector3d::UnitZ()).toRotationMatrix() *
                      motion.linear();
    out.push_back(out.back() * motion);
  }
  return out;
}

IngestFrame FrameOf(const readers::LabelledScan& s, uint64_t seq, const Transform3d& T_odom_sensor) {
  IngestFrame f;
  f.seq = seq;
  f.timestamp_s = s.timestamp_s;
  f.points_sensor = s.points_sensor;
  f.T_odom_base = T_odom_sensor;  // base = sensor
  return f;
}

// The map frame in the odometry frame of a robot with no prior: anywhere, shifted and turned away.
Transform3d OdometryFrameElsewhere() {
  Transform3d T_odom_map = Transform3d::Identity();
  T_odom_map.linear() = Eigen::AngleAxisd(2.0, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  T_odom_map.translation() = Eigen::Vector3d(300, -40, 0);
  return T_odom_map;
}

dynamics::DynamicsConfig AllStatic() {
  dynamics::DynamicsConfig c;
  c.estimator = dynamics::kAllStaticEstimator;
  return c;
}

class MapLocalizationTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    auto scans = TrackingScans(0, 24);
    ASSERT_TRUE(scans.ok()) << scans.status().ToString();
    scans_ = new std::vector<readers::LabelledScan>(std::move(*scans));
    auto map = mapping::MultiClassMap::Create({});
    ASSERT_TRUE(map.ok());
    map_ = map->release();
    auto mapper = RobotPipeline::Create("mapper", AllStatic());
    ASSERT_TRUE(mapper.ok());
    for (size_t i = 0; i < scans_->size(); i += 2) {  // the odd frames are not in the map
      IngestFrame f = FrameOf((*scans_)[i], i + 1, (*scans_)[i].T_map_sensor);
      f.T_map_sensor = (*scans_)[i].T_map_sensor;
      ASSERT_TRUE((*mapper)->Process(f, *map_).ok());
    }
  }
  static void TearDownTestSuite() {
    delete map_;
    delete scans_;
  }
  static MapLocalization Localization() {
    MapLocalization m;
    m.map = std::make_shared<MapStaticView>(*map_);
    return m;
  }
  static double ErrorM(const FramePose& p, size_t i) {
    return (p.T_map_sensor.translation() - (*scans_)[i].T_map_sensor.translation()).norm();
  }
  static std::vector<readers::LabelledScan>* scans_;
  static mapping::MultiClassMap* map_;
};
std::vector<readers::LabelledScan>* MapLocalizationTest::scans_ = nullptr;
mapping::MultiClassMap* MapLocalizationTest::map_ = nullptr;

TEST_F(MapLocalizationTest, ARobotThatGavePosesIsTrackedInTheMapDespiteDrift) {
  const std::vector<Transform3d> odometry = DriftingOdometry(*scans_);
  PoseTracker tracker({}, Localization());
  PoseTracker dead_reckoning;
  double worst_registered = 0.0, last_odometry = 0.0;
  for (size_t i = 0; i < scans_->size(); ++i) {
    IngestFrame f = FrameOf((*scans_)[i], i + 1, odometry[i]);
    if (i == 0) f.T_map_sensor = (*scans_)[0].T_map_sensor;
    auto pose = tracker.Resolve(f);
    auto chained = dead_reckoning.Resolve(f);
    ASSERT_TRUE(pose.ok() && chained.ok());
    if (i == 0) continue;
    EXPECT_EQ(pose->source, PoseSource::kRegistered) << i;
    EXPECT_TRUE(pose->converged) << i;
    ASSERT_TRUE(pose->covariance_x_y_yaw.has_value());
    EXPECT_GT((*pose->covariance_x_y_yaw)(0, 0), 0.0);
    worst_registered = std::max(worst_registered, ErrorM(*pose, i));
    last_odometry = ErrorM(*chained, i);
  }
  EXPECT_LT(worst_registered, 0.25);
  // The odometry alone has drifted well beyond that by the end.
  EXPECT_GT(last_odometry, 2 * worst_registered);
}

TEST_F(MapLocalizationTest, ARobotWithNoPriorIsFoundAndNotMappedBeforeItIsConfirmed) {
  const std::vector<Transform3d> odometry = DriftingOdometry(*scans_);
  const Transform3d T_odom_map = OdometryFrameElsewhere();
  auto robot = RobotPipeline::Create("r2", AllStatic(), {}, nullptr, Localization());
  ASSERT_TRUE(robot.ok());
  const MapLocalization defaults;
  int converged_at = -1;
  for (size_t i = 5; i < 15; ++i) {
    auto prepared = (*robot)->Prepare(FrameOf((*scans_)[i], i + 1, T_odom_map * odometry[i]));
    ASSERT_TRUE(prepared.ok()) << prepared.status().ToString();
    const FrameResult& r = prepared->result;
    EXPECT_EQ(r.pose.source, PoseSource::kRegistered) << i;
    EXPECT_EQ(r.integrated, r.pose.converged) << i;
    if (converged_at < 0 && r.pose.converged) converged_at = static_cast<int>(i);
    if (r.pose.converged) {
      EXPECT_LT(ErrorM(r.pose, i), 0.3) << i;
    }
  }
  // The search's frame and two more.
  EXPECT_EQ(converged_at, 5 + defaults.confirm_frames - 1);
}

// A robot restored from the state of another halfway through its relocalization (the search's
// candidate held one frame of three) goes on as that one does: the same poses, confirmed at the
// same frame. Restored without the candidate it would search again and be confirmed later.
TEST_F(MapLocalizationTest, ARelocalizationGoesOnFromARestoredState) {
  const std::vector<Transform3d> odometry = DriftingOdometry(*scans_);
  const Transform3d T_odom_map = OdometryFrameElsewhere();
  auto original = RobotPipeline::Create("r5", AllStatic(), {}, nullptr, Localization());
  auto restored = RobotPipeline::Create("r5", AllStatic(), {}, nullptr, Localization());
  ASSERT_TRUE(original.ok() && restored.ok());
  const auto frame = [&](size_t i) { return FrameOf((*scans_)[i], i + 1, T_odom_map * odometry[i]); };
  for (size_t i = 5; i <= 6; ++i) ASSERT_TRUE((*original)->Prepare(frame(i)).ok());
  ASSERT_FALSE((*original)->poses().last()->converged);
  auto state = DecodePipelineState(EncodePipelineState((*original)->State()));
  ASSERT_TRUE(state.ok()) << state.status().ToString();
  EXPECT_TRUE(state->poses.candidate_T_map_odom.has_value());
  EXPECT_EQ(state->poses.candidate_frames, 2);
  (*restored)->Restore(std::move(*state));
  for (size_t i = 7; i <= 9; ++i) {
    auto a = (*original)->Prepare(frame(i));
    auto b = (*restored)->Prepare(frame(i));
    ASSERT_TRUE(a.ok() && b.ok());
    EXPECT_EQ(a->result.pose.converged, b->result.pose.converged) << i;
    EXPECT_TRUE(a->result.pose.T_map_sensor.isApprox(b->result.pose.T_map_sensor, 1e-9)) << i;
    if (i == 7) {
      EXPECT_TRUE(b->result.pose.converged);
    }
  }
}

TEST_F(MapLocalizationTest, ARobotOnAnEmptyMapMapsInItsOdometryFrameAndIsTrackedInIt) {
  auto map = mapping::MultiClassMap::Create({});
  ASSERT_TRUE(map.ok());
  MapLocalization m;
  m.map = std::make_shared<MapStaticView>(**map);
  auto robot = RobotPipeline::Create("r3", AllStatic(), {}, nullptr, m);
  ASSERT_TRUE(robot.ok());
  // Exact odometry in a frame of its own: the registered poses stay near where the odometry
  // says; the map is the robot's own, so they drift from it as LiDAR odometry does (0.25 m
  // after 2.5 m here, the scans uncompensated and the moving cars taken for static).
  Transform3d T_odom_map = Transform3d::Identity();
  T_odom_map.translation() = Eigen::Vector3d(-7, 3, 0);
  for (size_t i = 0; i < 8; ++i) {
    const Transform3d T_odom_sensor = T_odom_map * (*scans_)[i].T_map_sensor;
    auto result = (*robot)->Process(FrameOf((*scans_)[i], i + 1, T_odom_sensor), **map);
    ASSERT_TRUE(result.ok()) << result.status().ToString();
    EXPECT_TRUE(result->integrated) << i;
    EXPECT_EQ(result->pose.source, i == 0 ? PoseSource::kOdometry : PoseSource::kRegistered) << i;
    EXPECT_LT((result->pose.T_map_sensor.translation() - T_odom_sensor.translation()).norm(), 0.4) << i;
  }
}

TEST_F(MapLocalizationTest, SweepCompensationMovesThePointsOfAllButTheFirstFrame) {
  SweepCompensation sweep;
  sweep.enabled = true;
  auto robot = RobotPipeline::Create("r4", AllStatic(), {}, nullptr, {}, sweep);
  ASSERT_TRUE(robot.ok());
  for (size_t i = 0; i < 3; ++i) {
    IngestFrame f = FrameOf((*scans_)[i], i + 1, (*scans_)[i].T_map_sensor);
    f.T_map_sensor = (*scans_)[i].T_map_sensor;
    auto prepared = (*robot)->Prepare(f);
    ASSERT_TRUE(prepared.ok());
    if (i == 0) {
      EXPECT_FALSE(prepared->compensated_points_sensor.has_value());
      continue;
    }
    ASSERT_TRUE(prepared->compensated_points_sensor.has_value());
    const std::vector<PointXYZI>& moved = *prepared->compensated_points_sensor;
    ASSERT_EQ(moved.size(), f.points_sensor.size());
    double largest = 0.0;
    for (size_t k = 0; k < moved.size(); ++k) {
      largest = std::max(largest, static_cast<double>(std::hypot(moved[k].x - f.points_sensor[k].x, moved[k].y - f.points_sensor[k].y)));
    }
    // ~0.35 m per frame and 0.8 deg of turn: points behind move by about half of that.
    EXPECT_GT(largest, 0.1);
    EXPECT_LT(largest, 1.5);
  }
  // A frame after a gap is left as it is.
  IngestFrame late = FrameOf((*scans_)[3], 4, (*scans_)[3].T_map_sensor);
  late.timestamp_s += 5.0;
  auto prepared = (*robot)->Prepare(late);
  ASSERT_TRUE(prepared.ok());
  EXPECT_FALSE(prepared->compensated_points_sensor.has_value());
}

// A view that counts the questions asked of the map it shows.
class CountingView final : public registration::StaticMapView {
 public:
  explicit CountingView(const mapping::MultiClassMap& map) : view_(map) {}
  std::vector<Eigen::Vector3d> StaticPoints(const Eigen::AlignedBox3d& box_map) const override {
    ++asked_;
    return view_.StaticPoints(box_map);
  }
  std::optional<Eigen::AlignedBox3d> Bounds() const override {
    ++asked_;
    return view_.Bounds();
  }
  uint64_t version() const override { return view_.version(); }
  int asked() const { return asked_.load(); }

 private:
  MapStaticView view_;
  mutable std::atomic<int> asked_{0};
};

// Recovery repeats registered poses: a robot found with no prior, confirmed and then tracked
// keeps the map's answers of each frame (PreparedFrame::map_answers_to_keep); a second robot
// given those answers (through their encoded form, as the scan log keeps them) resolves the same
// poses bit for bit without asking its map anything, though its map is empty.
TEST_F(MapLocalizationTest, AFrameResolvedFromKeptAnswersHasThePoseOfItsFirstResolve) {
  const std::vector<Transform3d> odometry = DriftingOdometry(*scans_);
  const Transform3d T_odom_map = OdometryFrameElsewhere();
  auto first = RobotPipeline::Create("first", AllStatic(), {}, nullptr, Localization());
  auto empty_map = mapping::MultiClassMap::Create({});
  ASSERT_TRUE(first.ok() && empty_map.ok());
  auto counting = std::make_shared<CountingView>(**empty_map);
  MapLocalization on_empty;
  on_empty.map = counting;
  auto again = RobotPipeline::Create("again", AllStatic(), {}, nullptr, on_empty);
  ASSERT_TRUE(again.ok());
  int searched = 0, tracked = 0;
  for (size_t i = 5; i < 20; ++i) {
    const IngestFrame f = FrameOf((*scans_)[i], i + 1, T_odom_map * odometry[i]);
    auto prepared = (*first)->Prepare(f);
    ASSERT_TRUE(prepared.ok()) << prepared.status().ToString();
    ASSERT_TRUE(prepared->map_answers_to_keep.has_value()) << i;
    const MapAnswers& kept = *prepared->map_answers_to_keep;
    searched += kept.found.has_value();
    tracked += kept.tracked.has_value();
    auto decoded = DecodeMapAnswers(EncodeMapAnswers(kept));
    ASSERT_TRUE(decoded.ok()) << decoded.status().ToString();
    EXPECT_TRUE(*decoded == kept) << i;
    auto replayed = (*again)->Prepare(f, &*decoded);
    ASSERT_TRUE(replayed.ok()) << replayed.status().ToString();
    EXPECT_FALSE(replayed->map_answers_to_keep.has_value()) << i;
    const FramePose& a = prepared->result.pose;
    const FramePose& b = replayed->result.pose;
    EXPECT_EQ(a.source, b.source) << i;
    EXPECT_EQ(a.converged, b.converged) << i;
    EXPECT_TRUE(a.T_map_sensor.matrix() == b.T_map_sensor.matrix()) << i;
    EXPECT_TRUE(a.covariance_x_y_yaw == b.covariance_x_y_yaw) << i;
    EXPECT_EQ(prepared->result.integrated, replayed->result.integrated) << i;
  }
  EXPECT_EQ(searched, 1);  // the search's frame; then its candidate is tracked
  EXPECT_EQ(tracked, 14);
  EXPECT_EQ(counting->asked(), 0);
  EXPECT_TRUE((*first)->poses().last()->converged);
  // Without the answers the empty map is asked, and has nothing.
  auto asked = (*again)->Prepare(FrameOf((*scans_)[20], 21, T_odom_map * odometry[20]));
  ASSERT_TRUE(asked.ok());
  EXPECT_GT(counting->asked(), 0);
  ASSERT_TRUE(asked->map_answers_to_keep.has_value());
  ASSERT_TRUE(asked->map_answers_to_keep->tracked.has_value());
  EXPECT_FALSE(asked->map_answers_to_keep->tracked->has_value());
}

// A frame the server estimates is estimated before it is registered, so the registration leaves
// out what the estimator calls moving. Frame 6 gets a SYNTHETIC ghost: 6000 points scattered
// 1-6 m above the road within 30 m. The motion prior (diffseq) calls those moving where the
// frames before saw through (about half; 3,253 when written), and the frame registers without
// them; registered first, with every point, the ghost is structure that fits nothing, and the
// registration does not hold (the frame falls back to odometry).
TEST_F(MapLocalizationTest, TheServersEstimateLeavesMovingPointsOutOfTheRegistration) {
  const std::vector<Transform3d> odometry = DriftingOdometry(*scans_);
  dynamics::DynamicsConfig motion_only;
  motion_only.estimator = dynamics::kDiffSeqEstimator;
  std::mt19937 rng(7);
  std::uniform_real_distribution<float> xy(-30.f, 30.f), z(-0.5f, 4.5f);
  std::vector<PointXYZI> ghost;
  while (ghost.size() < 6000) {
    const float x = xy(rng), y = xy(rng);
    if (std::abs(x) > 4.f || std::abs(y) > 4.f) ghost.push_back({x, y, z(rng), 0.3f});
  }
  for (const bool estimate_first : {true, false}) {
    MapLocalization m = Localization();
    m.estimate_before_registration = estimate_first;
    auto robot = RobotPipeline::Create("ghost", motion_only, {}, nullptr, m);
    ASSERT_TRUE(robot.ok());
    for (size_t i = 0; i <= 6; ++i) {
      IngestFrame f = FrameOf((*scans_)[i], i + 1, odometry[i]);
      if (i == 0) f.T_map_sensor = (*scans_)[0].T_map_sensor;
      if (i == 6) f.points_sensor.insert(f.points_sensor.end(), ghost.begin(), ghost.end());
      auto prepared = (*robot)->Prepare(f);
      ASSERT_TRUE(prepared.ok()) << prepared.status().ToString();
      const FrameResult& r = prepared->result;
      if (i == 0) continue;
      if (i < 6 || estimate_first) {
        EXPECT_EQ(r.pose.source, PoseSource::kRegistered) << i << (estimate_first ? " estimated first" : "");
        EXPECT_LT(ErrorM(r.pose, i), 0.3) << i;
      } else {
        EXPECT_NE(r.pose.source, PoseSource::kRegistered) << "the ghost did not spoil the registration";
      }
      if (i == 6) {
        size_t ghost_moving = 0;
        for (size_t k = f.points_sensor.size() - ghost.size(); k < f.points_sensor.size(); ++k) {
          ghost_moving += prepared->probabilities[k].p_moving > prepared->probabilities[k].p_static;
        }
        std::printf("estimate first %d: %zu of %zu ghost points moving, pose source %d\n", estimate_first,
                    ghost_moving, ghost.size(), static_cast<int>(r.pose.source));
        if (estimate_first) {
          EXPECT_GT(ghost_moving, ghost.size() / 3);
        }
      }
    }
  }
}

TEST(MapAnswersTest, EveryFormRoundTripsAndACutOneIsDataLoss) {
  RegisteredFix fix;
  fix.T_map_sensor.translation() = Eigen::Vector3d(1.5, -2.25, 0.125);
  fix.covariance_x_y_yaw = Eigen::Matrix3d::Identity() * 0.02;
  fix.structure_inlier_fraction = 0.7;
  std::vector<MapAnswers> forms(7);
  forms[1].holds_something = false;
  forms[2].tracked = std::optional<RegisteredFix>();
  forms[3].tracked = fix;
  forms[4].holds_something = true;
  forms[4].found = fix;
  forms[4].ambiguity = 0.8;
  FramePose localized;
  localized.source = PoseSource::kLocalized;
  localized.T_map_base.translation() = Eigen::Vector3d(10.0, 20.0, 0.5);
  localized.converged = true;
  forms[5].localized = localized;
  localized.covariance_x_y_yaw = Eigen::Matrix3d::Identity() * 4.0;
  localized.converged = false;
  forms[6].localized = localized;
  for (const MapAnswers& a : forms) {
    const std::string bytes = EncodeMapAnswers(a);
    auto decoded = DecodeMapAnswers(bytes);
    ASSERT_TRUE(decoded.ok()) << decoded.status().ToString();
    EXPECT_TRUE(*decoded == a);
    for (size_t cut = 0; cut < bytes.size(); ++cut) {
      EXPECT_EQ(DecodeMapAnswers(bytes.substr(0, cut)).status().code(), StatusCode::kDataLoss) << cut;
    }
    EXPECT_EQ(DecodeMapAnswers(bytes + "x").status().code(), StatusCode::kDataLoss);
  }
  EXPECT_FALSE(forms[3] == forms[2]);
  EXPECT_FALSE(forms[5] == forms[6]);
}

TEST(PipelineStateTest, ARegisteredPoseRoundTrips) {
  PipelineState state;
  FramePose pose;
  pose.source = PoseSource::kRegistered;
  pose.converged = false;
  pose.covariance_x_y_yaw = Eigen::Matrix3d::Identity() * 0.01;
  state.poses.last = pose;
  state.poses.had_map_pose = true;
  auto decoded = DecodePipelineState(EncodePipelineState(state));
  ASSERT_TRUE(decoded.ok()) << decoded.status().ToString();
  ASSERT_TRUE(decoded->poses.last.has_value());
  EXPECT_EQ(decoded->poses.last->source, PoseSource::kRegistered);
  EXPECT_FALSE(decoded->poses.last->converged);
}

}  // namespace
}  // namespace mapserver::pipeline
