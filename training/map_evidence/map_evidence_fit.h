// Fitting the map-evidence fusion (server/core/mapping/map_evidence.h) on labelled scans, and the
// pass both the fit and `mapeval dynamics` run: a sequence of scans estimated, fused with the
// map built from the scans before each one, and integrated, as the server would have it.
// Thread-safety: plain functions; the estimator and the map are used from the calling thread.
#pragma once

#include <array>
#include <functional>
#include <span>
#include <vector>

#include "common/dynamic_probabilities.h"
#include "common/status.h"
#include "readers/labelled_scans.h"
#include "server/core/dynamics/estimator.h"
#include "server/core/mapping/map_evidence.h"
#include "server/core/mapping/multi_class_map.h"

namespace mapserver::training {

// One labelled point for the fit: the estimator's probabilities, the map's evidence, the truth.
struct MapEvidenceSample {
  DynamicProbabilities estimate;
  mapping::MapEvidence evidence{};
  DynamicType truth = DynamicType::kStatic;
};

struct MapEvidenceFitOptions {
  // Per-class weight of a sample's loss (static, movable, moving): rare classes count more.
  std::array<double, kNumDynamicTypes> class_weights = {1.0, 1.0, 1.0};
  double l2 = 1e-3;  // ridge on the weights, per weighted sample
  int max_iterations = 50;
  // Features whose weights stay 0 (for both classes): e.g. kKnown, which would otherwise only
  // re-calibrate the estimator on the fit scans instead of weighing what the map says.
  std::array<bool, mapping::kNumMapEvidenceFeatures> fixed_zero{};
};

struct MapEvidenceFitReport {
  int iterations = 0;
  double loss_before = 0;  // weighted mean negative log-likelihood with all weights 0
  double loss_after = 0;
  size_t samples = 0;
};

// The weights minimising the class-weighted negative log-likelihood of the truth under
// FuseMapEvidence (a multinomial logistic regression whose offsets are the estimator's log
// probabilities), by Newton's method with a backtracking line search. INVALID_ARGUMENT without
// samples of at least two classes.
StatusOr<mapping::MapEvidenceModel> FitMapEvidenceModel(std::span<const MapEvidenceSample> samples,
                                                        const MapEvidenceFitOptions& options,
                                                        MapEvidenceFitReport* report = nullptr);

// What the pass hands over for scan i: the estimator's probabilities, the map's evidence (all
// zero before the first integrated scan), the probabilities the scan was integrated with (fused
// when a model was given, else the estimator's), and the ms the evidence read and fusion took.
struct MapAwareScan {
  size_t index = 0;
  std::span<const DynamicProbabilities> estimate;
  std::span<const mapping::MapEvidence> evidence;
  std::span<const DynamicProbabilities> integrated;
  double evidence_ms = 0;
  double estimate_ms = 0;
};

// Estimates scans[i] in order with `estimator` (frames with their poses, as the server sees
// them), reads the evidence of `map` at its points, fuses when `fusion` is set, calls visit, and
// integrates the scan into `map` with the probabilities it ended with. Scans without a pose are
// estimated and visited but neither read against nor integrated into the map. The evidence is
// read with the fusion's free radius, or `free_radius_cells` without a fusion.
Status RunMapAware(dynamics::DynamicsEstimator& estimator, std::span<const readers::LabelledScan> scans,
                   mapping::MultiClassMap& map, const mapping::MapEvidenceModel* fusion,
                   const std::function<void(const MapAwareScan&)>& visit,
                   int free_radius_cells = mapping::kDefaultFreeRadiusCells);

}  // namespace mapserver::training
