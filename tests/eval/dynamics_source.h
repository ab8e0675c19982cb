// Where the evaluations get per-point dynamic probabilities from (DESIGN §1 step 1).
//
// The real dynamics estimator (thesis ch. 4, 5, 7.3.1) is a later issue. Until it lands the
// default source is `synthetic-noisy-labels`: a seeded noisy classifier derived from the ground
// truth labels. It is NOT an estimator, and every output that uses it says so through
// Description(). `oracle-labels` returns the labels with certainty (a reference).
//
// Thread-safety: Estimate is const and reentrant (its randomness is seeded per call).
#pragma once

#include <cstdint>
#include <memory>
#include <span>
#include <string>
#include <vector>

#include "common/dynamic_probabilities.h"
#include "common/scan.h"
#include "common/status.h"

namespace mapserver::eval {

class DynamicsSource {
 public:
  virtual ~DynamicsSource() = default;

  // Short name, as chosen on the command line.
  virtual std::string Name() const = 0;
  // What every output that uses this source prints as "measurement_source".
  virtual std::string Description() const = 0;

  // Per point of one scan (sensor frame) its DynamicProbabilities, given the per-point ground
  // truth `truth` (same size as `points_sensor`). `scan_id` identifies the scan: the same id
  // gives the same output, different ids independent noise.
  virtual std::vector<DynamicProbabilities> Estimate(std::span<const PointXYZI> points_sensor,
                                                     std::span<const DynamicType> truth,
                                                     uint64_t scan_id) const = 0;
};

struct NoisyLabelOptions {
  // Probability that the argmax of a point's probabilities is its true type; otherwise the
  // argmax is one of the two other types, each with half the rest.
  double accuracy = 0.8;
  // Dirichlet concentration of the argmax bin and of the two others.
  double concentration_argmax = 4.0;
  double concentration_other = 1.0;
  uint64_t seed = 1;
};
// OK when accuracy is in [0, 1] and both concentrations are finite and positive.
Status ValidateNoisyLabelOptions(const NoisyLabelOptions& options);

inline constexpr char kNoisyLabelsName[] = "synthetic-noisy-labels";
inline constexpr char kNoisyLabelsDescription[] =
    "synthetic-noisy-labels (label-derived, not an estimator)";
inline constexpr char kOracleLabelsName[] = "oracle-labels";

// Per point: draws the argmax type (the true type with probability `accuracy`), then a Dirichlet
// sample with the larger concentration on that type; if another bin came out larger the two are
// swapped, so the argmax is always the drawn type.
class NoisyLabelSource : public DynamicsSource {
 public:
  // Options are validated by MakeDynamicsSource; here they are asserted.
  explicit NoisyLabelSource(const NoisyLabelOptions& options);
  std::string Name() const override { return kNoisyLabelsName; }
  std::string Description() const override { return kNoisyLabelsDescription; }
  std::vector<DynamicProbabilities> Estimate(std::span<const PointXYZI> points_sensor,
                                             std::span<const DynamicType> truth,
                                             uint64_t scan_id) const override;
  const NoisyLabelOptions& options() const { return options_; }

 private:
  NoisyLabelOptions options_;
};

// The ground truth with certainty.
class OracleLabelSource : public DynamicsSource {
 public:
  std::string Name() const override { return kOracleLabelsName; }
  std::string Description() const override {
    return "oracle-labels (ground truth with certainty, a reference, not an estimator)";
  }
  std::vector<DynamicProbabilities> Estimate(std::span<const PointXYZI> points_sensor,
                                             std::span<const DynamicType> truth,
                                             uint64_t scan_id) const override;
};

// By name: "synthetic-noisy-labels" or "oracle-labels". INVALID_ARGUMENT for another name or
// bad noisy-label options (naming the option).
StatusOr<std::unique_ptr<DynamicsSource>> MakeDynamicsSource(const std::string& name,
                                                             const NoisyLabelOptions& options);

}  // namespace mapserver::eval
