// The map-evidence fit (training/map_evidence): on synthetic samples drawn from a known fusion it
// recovers the weights; on degenerate input it says what is missing.
#include "training/map_evidence/map_evidence_fit.h"

#include <gtest/gtest.h>

#include <random>

namespace mapserver::training {
namespace {

using mapping::kFreeSeen;
using mapping::kKnown;
using mapping::kNumMapEvidenceFeatures;
using mapping::kRichHits;
using mapping::kRichStatic;

// Synthetic samples: random estimator probabilities and evidence (a third of the points in
// unknown cells), the truth drawn from FuseMapEvidence under `truth_model`.
std::vector<MapEvidenceSample> SyntheticSamples(const mapping::MapEvidenceModel& truth_model, size_t n) {
  std::mt19937 rng(11);
  std::uniform_real_distribution<float> u(0.f, 1.f);
  std::vector<MapEvidenceSample> out;
  for (size_t i = 0; i < n; ++i) {
    MapEvidenceSample s;
    s.estimate = DynamicProbabilities::Normalized(u(rng) + 0.05f, u(rng) + 0.05f, u(rng) + 0.05f);
    if (i % 3 != 0) {
      s.evidence[kKnown] = 1.f;
      if (u(rng) < 0.5f) {
        s.evidence[kFreeSeen] = 3.f * u(rng);
      } else {
        s.evidence[kRichStatic] = u(rng);
        s.evidence[mapping::kRichMovable] = u(rng) * (1.f - s.evidence[kRichStatic]);
        s.evidence[mapping::kRichMoving] = 1.f - s.evidence[kRichStatic] - s.evidence[mapping::kRichMovable];
        s.evidence[mapping::kRichMiss] = 0.5f * u(rng);
        s.evidence[kRichHits] = 2.f * u(rng);
      }
    }
    const DynamicProbabilities p = mapping::FuseMapEvidence(truth_model, s.estimate, s.evidence);
    const float r = u(rng);
    s.truth = r < p.p_static ? DynamicType::kStatic
                             : (r < p.p_static + p.p_movable ? DynamicType::kMovable : DynamicType::kMoving);
    out.push_back(s);
  }
  return out;
}

TEST(MapEvidenceFitTest, RecoversTheWeightsOfSyntheticSamples) {
  mapping::MapEvidenceModel truth;
  truth.weights[1][kFreeSeen] = 1.5f;   // moving where free space was seen
  truth.weights[0][kRichStatic] = -2.f; // not movable where the map says static
  truth.weights[1][kRichStatic] = -1.f;
  truth.weights[0][kRichHits] = 0.5f;
  truth.weights[0][kKnown] = -0.5f;
  const std::vector<MapEvidenceSample> samples = SyntheticSamples(truth, 60000);
  MapEvidenceFitOptions o;
  o.l2 = 1e-6;
  MapEvidenceFitReport report;
  auto fit = FitMapEvidenceModel(samples, o, &report);
  ASSERT_TRUE(fit.ok()) << fit.status().ToString();
  EXPECT_LT(report.loss_after, report.loss_before);
  EXPECT_GT(report.iterations, 1);
  for (size_t k = 0; k < 2; ++k) {
    for (size_t j = 0; j < kNumMapEvidenceFeatures; ++j) {
      EXPECT_NEAR(fit->weights[k][j], truth.weights[k][j], 0.25) << "class " << k + 1 << " feature "
                                                                  << mapping::MapEvidenceFeatureNames()[j];
    }
  }
  // Weights that are zero in truth come out small, the large ones large: the fit is not the prior.
  EXPECT_GT(fit->weights[1][kFreeSeen], 1.2f);
  EXPECT_LT(fit->weights[0][kRichStatic], -1.6f);
}

TEST(MapEvidenceFitTest, NeedsTwoClasses) {
  std::vector<MapEvidenceSample> one_class(10);
  for (auto& s : one_class) s.evidence[kKnown] = 1.f;
  auto fit = FitMapEvidenceModel(one_class, MapEvidenceFitOptions{});
  ASSERT_FALSE(fit.ok());
  EXPECT_NE(fit.status().message().find("samples"), std::string::npos);
  EXPECT_FALSE(FitMapEvidenceModel({}, MapEvidenceFitOptions{}).ok());
}

}  // namespace
}  // namespace mapserver::training
