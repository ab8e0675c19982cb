// The dynamics estimators behind one interface, with the committed default models, on real
// KITTI tracking scans.
#include "server/core/dynamics/estimators.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>

#include "readers/labelled_scans.h"
#include "tests/testdata/testdata.h"
#include "training/cnn/cnn_dataset.h"

namespace mapserver::dynamics {
namespace {

DynamicsFrame FrameOf(const readers::LabelledScan& s) {
  DynamicsFrame f;
  f.points_sensor = s.points_sensor;
  f.T_map_sensor = s.T_map_sensor;
  f.has_pose = s.has_pose;
  f.timestamp_s = s.timestamp_s;
  return f;
}

const std::vector<readers::LabelledScan>& HeldOutScans() {
  static const std::vector<readers::LabelledScan> scans = [] {
    readers::KittiLoadOptions o;
    o.first_scan = 76;  // held-out part of the sequence (training used scans 0..69)
    o.num_scans = 6;
    o.remove_ground = false;
    auto loaded = readers::LoadKittiTracking(testdata::DataPath("kitti-tracking-0000"), o);
    EXPECT_TRUE(loaded.ok()) << loaded.status().message();
    return loaded.ok() ? *loaded : std::vector<readers::LabelledScan>{};
  }();
  return scans;
}

// The mean p_movable + p_moving of a scan's labelled points, by their truth (static or not).
struct DynamicShares {
  double on_dynamic = 0, on_static = 0;
  size_t n_dynamic = 0, n_static = 0;
  // Failure where the sizes differ or a distribution is not valid.
  ::testing::AssertionResult Add(const DynamicProbabilitiesPerPoint& p, const readers::LabelledScan& s) {
    if (p.size() != s.points_sensor.size()) return ::testing::AssertionFailure() << p.size() << " probabilities";
    for (size_t i = 0; i < p.size(); ++i) {
      if (!p[i].IsValid()) return ::testing::AssertionFailure() << "point " << i << " is not a distribution";
      if (!s.labelled[i]) continue;
      const double dyn = static_cast<double>(p[i].p_movable + p[i].p_moving);
      const bool is_static = s.truth[i] == DynamicType::kStatic;
      (is_static ? on_static : on_dynamic) += dyn;
      ++(is_static ? n_static : n_dynamic);
    }
    return ::testing::AssertionSuccess();
  }
  double MeanOnDynamic() const { return on_dynamic / static_cast<double>(n_dynamic); }
  double MeanOnStatic() const { return on_static / static_cast<double>(n_static); }
};

TEST(DynamicsEstimatorsTest, ConfigErrorsNameTheField) {
  DynamicsConfig c;
  c.estimator = "magic";
  auto e = MakeDynamicsEstimator(c);
  ASSERT_FALSE(e.ok());
  EXPECT_EQ(e.status().code(), StatusCode::kInvalidArgument);
  EXPECT_NE(e.status().message().find("dynamics.estimator"), std::string::npos);
  c = DynamicsConfig{};
  c.estimator = kForestEstimator;
  const testdata::TempDir empty;
  c.model_dir = empty.path();
  e = MakeDynamicsEstimator(c);
  ASSERT_FALSE(e.ok());
  EXPECT_NE(e.status().message().find(kForest2ClassModelFile), std::string::npos);
  c = DynamicsConfig{};
  c.motion.margin_m = -1;
  EXPECT_NE(MakeDynamicsEstimator(c).status().message().find("motion_prior.margin_m"), std::string::npos);
}

// Every estimator: one valid distribution per point; the learned ones find the dynamic points.
TEST(DynamicsEstimatorsTest, EveryEstimatorGivesValidProbabilitiesOnRealScans) {
  const auto& scans = HeldOutScans();
  ASSERT_EQ(scans.size(), 6u);
  for (const std::string& name : DynamicsEstimatorNames()) {
    SCOPED_TRACE(name);
    DynamicsConfig c;
    c.estimator = name;
    auto e = MakeDynamicsEstimator(c);
    ASSERT_TRUE(e.ok()) << e.status().message();
    EXPECT_EQ((*e)->Name(), name);
    DynamicShares shares;
    for (const readers::LabelledScan& s : scans) {
      auto p = (*e)->Estimate(FrameOf(s));
      ASSERT_TRUE(p.ok()) << p.status().message();
      ASSERT_TRUE(shares.Add(*p, s));
    }
    ASSERT_GT(shares.n_dynamic, 1000u);
    const double mean_dynamic = shares.MeanOnDynamic();
    const double mean_static = shares.MeanOnStatic();
    std::printf("%s: mean p_dynamic on dynamic points %.3f, on static points %.3f\n", name.c_str(), mean_dynamic,
                mean_static);
    if (name == kAllStaticEstimator) {
      EXPECT_EQ(mean_dynamic, 0.0);
    } else {
      EXPECT_GT(mean_dynamic, 2.0 * mean_static);
    }
    const DynamicsStageTimes& t = (*e)->last_stage_times();
    if (name != kAllStaticEstimator) {
      EXPECT_GT(t.range_image_ms, 0.0);
    }
  }
}

TEST(DynamicsEstimatorsTest, FramesWithoutPoseGetNoMotionEvidence) {
  const auto& scans = HeldOutScans();
  ASSERT_FALSE(scans.empty());
  DynamicsConfig c;
  c.estimator = kDiffSeqEstimator;
  auto e = MakeDynamicsEstimator(c);
  ASSERT_TRUE(e.ok());
  for (const readers::LabelledScan& s : scans) {
    DynamicsFrame f = FrameOf(s);
    f.has_pose = false;
    auto p = (*e)->Estimate(f);
    ASSERT_TRUE(p.ok());
    for (const DynamicProbabilities& q : *p) ASSERT_EQ(q.p_moving, 0.f);
  }
}

std::string CommittedModelDir() { return DynamicsConfig{}.ResolvedModelDir(); }

RangeImageConfig RowsImage(int rows) {
  RangeImageConfig image;
  image.height = rows;
  return image;
}

TEST(DynamicsEstimatorsTest, CnnFileIsThePerSensorModelWhereOneWasTrainedForTheRows) {
  const std::string dir = CommittedModelDir();
  EXPECT_EQ(CnnModelPathFor(dir, RowsImage(64)), dir + "/cnn.onnx");
  EXPECT_EQ(CnnModelPathFor(dir, RowsImage(32)), dir + "/cnn_32rows.onnx");
  EXPECT_EQ(CnnModelPathFor(dir, RowsImage(16)), dir + "/cnn_16rows.onnx");
  EXPECT_EQ(CnnModelPathFor(dir, RowsImage(8)), dir + "/cnn.onnx");  // none trained: the 64-row one
}

TEST(DynamicsEstimatorsTest, PerSensorCnnTrainedForAnotherImageIsRefusedNamingTheFile) {
  const testdata::TempDir dir;
  // The 32-row model posing as the 16-row one.
  std::filesystem::copy_file(CommittedModelDir() + "/cnn_32rows.onnx", dir.File("cnn_16rows.onnx"));
  std::filesystem::copy_file(CommittedModelDir() + "/cnn_32rows.json", dir.File("cnn_16rows.json"));
  DynamicsConfig c;
  c.model_dir = dir.path();
  c.image = RowsImage(16);
  auto e = MakeDynamicsEstimator(c);
  ASSERT_FALSE(e.ok());
  EXPECT_EQ(e.status().code(), StatusCode::kInvalidArgument);
  EXPECT_NE(e.status().message().find("cnn_16rows.onnx"), std::string::npos) << e.status().message();
  EXPECT_NE(e.status().message().find("dynamics.range_image"), std::string::npos) << e.status().message();
}

// A forest trained for a sensor's rows (train_dynamics_forest --beams) is the one loaded for that
// sensor; the default is loaded for the others. Shown with a per-sensor file that does not load.
TEST(DynamicsEstimatorsTest, ForestFileIsThePerSensorModelWhereOneWasTrainedForTheRows) {
  const testdata::TempDir dir;
  std::filesystem::copy_file(CommittedModelDir() + "/forest_2class.yml.gz", dir.File("forest_2class.yml.gz"));
  std::ofstream(dir.File("forest_2class_16rows.yml.gz")) << "not a model";
  EXPECT_EQ(ForestModelPathFor(dir.path(), 2, RowsImage(16)), dir.File("forest_2class_16rows.yml.gz"));
  EXPECT_EQ(ForestModelPathFor(dir.path(), 2, RowsImage(32)), dir.File("forest_2class.yml.gz"));
  EXPECT_EQ(ForestModelPathFor(dir.path(), 3, RowsImage(16)), dir.File("forest_3class.yml.gz"));
  DynamicsConfig c;
  c.estimator = kForestEstimator;
  c.model_dir = dir.path();
  c.image = RowsImage(32);
  EXPECT_TRUE(MakeDynamicsEstimator(c).ok());
  c.image = RowsImage(16);
  auto e = MakeDynamicsEstimator(c);
  ASSERT_FALSE(e.ok());
  EXPECT_NE(e.status().message().find("forest_2class_16rows.yml.gz"), std::string::npos) << e.status().message();
}

// 16- and 32-beam scans DERIVED from the held-out HDL-64 scans, with the sensor's range image of
// one row per beam: the per-sensor CNN gives a valid distribution per point and finds the moving
// and movable points.
TEST(DynamicsEstimatorsTest, PerSensorCnnFindsTheDynamicPointsOfDerivedScans) {
  const auto& scans = HeldOutScans();
  ASSERT_EQ(scans.size(), 6u);
  for (const int beams : {16, 32}) {
    SCOPED_TRACE(beams);
    DynamicsConfig c;
    c.image = RowsImage(beams);
    auto e = MakeDynamicsEstimator(c);
    ASSERT_TRUE(e.ok()) << e.status().message();
    DynamicShares shares;
    for (const readers::LabelledScan& full : scans) {
      const readers::LabelledScan s = training::KeepEveryNthRing(full, 64 / beams, RangeImageConfig{});
      ASSERT_LT(s.points_sensor.size(), full.points_sensor.size() * 2 / static_cast<size_t>(64 / beams) + 1);
      auto p = (*e)->Estimate(FrameOf(s));
      ASSERT_TRUE(p.ok()) << p.status().message();
      ASSERT_TRUE(shares.Add(*p, s));
    }
    ASSERT_GT(shares.n_dynamic, 100u);
    EXPECT_GT(shares.MeanOnDynamic(), 3.0 * shares.MeanOnStatic());
  }
}

}  // namespace
}  // namespace mapserver::dynamics
