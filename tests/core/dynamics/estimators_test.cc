// The dynamics estimators behind one interface, with the committed default models, on real
// KITTI tracking scans.
#include "server/core/dynamics/estimators.h"

#include <gtest/gtest.h>

#include "readers/labelled_scans.h"
#include "tests/testdata/testdata.h"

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
    double dyn_on_dynamic = 0, dyn_on_static = 0;
    size_t n_dynamic = 0, n_static = 0;
    for (const readers::LabelledScan& s : scans) {
      auto p = (*e)->Estimate(FrameOf(s));
      ASSERT_TRUE(p.ok()) << p.status().message();
      ASSERT_EQ(p->size(), s.points_sensor.size());
      for (size_t i = 0; i < p->size(); ++i) {
        ASSERT_TRUE((*p)[i].IsValid()) << "point " << i;
        if (!s.labelled[i]) continue;
        const double dyn = static_cast<double>((*p)[i].p_movable + (*p)[i].p_moving);
        if (s.truth[i] == DynamicType::kStatic) {
          dyn_on_static += dyn;
          ++n_static;
        } else {
          dyn_on_dynamic += dyn;
          ++n_dynamic;
        }
      }
    }
    ASSERT_GT(n_dynamic, 1000u);
    const double mean_dynamic = dyn_on_dynamic / static_cast<double>(n_dynamic);
    const double mean_static = dyn_on_static / static_cast<double>(n_static);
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

}  // namespace
}  // namespace mapserver::dynamics
