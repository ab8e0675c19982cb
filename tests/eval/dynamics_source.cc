#include "tests/eval/dynamics_source.h"

#include <array>
#include <cassert>
#include <cmath>

#include "tests/eval/eval_random.h"

namespace mapserver::eval {

Status ValidateNoisyLabelOptions(const NoisyLabelOptions& options) {
  if (!(options.accuracy >= 0.0 && options.accuracy <= 1.0)) {
    return InvalidArgumentError("noise accuracy: expected a value in [0, 1], got " +
                                std::to_string(options.accuracy));
  }
  const auto ok = [](double c) { return std::isfinite(c) && c > 0.0; };
  if (!ok(options.concentration_argmax) || !ok(options.concentration_other)) {
    return InvalidArgumentError("noise concentrations: expected finite positive values");
  }
  return Status::Ok();
}

NoisyLabelSource::NoisyLabelSource(const NoisyLabelOptions& options) : options_(options) {
  assert(ValidateNoisyLabelOptions(options).ok());
}

std::vector<DynamicProbabilities> NoisyLabelSource::Estimate(
    std::span<const PointXYZI> points_sensor, std::span<const DynamicType> truth,
    uint64_t scan_id) const {
  assert(points_sensor.size() == truth.size());
  (void)points_sensor;  // the noise does not depend on where the point is
  EvalRng rng(MixSeed(options_.seed, scan_id));
  std::vector<DynamicProbabilities> out;
  out.reserve(truth.size());
  for (const DynamicType t : truth) {
    const int label = static_cast<int>(t);
    int argmax = label;
    if (rng.Uniform() >= options_.accuracy) {
      argmax = (label + 1 + static_cast<int>(rng.Below(2))) % kNumDynamicTypes;
    }
    std::array<float, kNumDynamicTypes> p{};
    while (true) {
      std::array<double, kNumDynamicTypes> g{};
      double sum = 0.0;
      for (int k = 0; k < kNumDynamicTypes; ++k) {
        g[static_cast<size_t>(k)] = rng.Gamma(k == argmax ? options_.concentration_argmax
                                                          : options_.concentration_other);
        sum += g[static_cast<size_t>(k)];
      }
      if (!(sum > 0.0)) continue;
      size_t largest = 0;
      for (size_t k = 1; k < g.size(); ++k) {
        if (g[k] > g[largest]) largest = k;
      }
      std::swap(g[largest], g[static_cast<size_t>(argmax)]);
      for (size_t k = 0; k < g.size(); ++k) p[k] = static_cast<float>(g[k] / sum);
      // A strict argmax also after rounding to float (a tie would let MostLikely pick another).
      const float top = p[static_cast<size_t>(argmax)];
      bool strict = true;
      for (size_t k = 0; k < p.size(); ++k) {
        if (k != static_cast<size_t>(argmax) && p[k] >= top) strict = false;
      }
      if (strict) break;
    }
    out.push_back({p[0], p[1], p[2]});
  }
  return out;
}

std::vector<DynamicProbabilities> OracleLabelSource::Estimate(
    std::span<const PointXYZI> points_sensor, std::span<const DynamicType> truth,
    uint64_t scan_id) const {
  (void)points_sensor;
  (void)scan_id;
  std::vector<DynamicProbabilities> out;
  out.reserve(truth.size());
  for (const DynamicType t : truth) out.push_back(DynamicProbabilities::Certain(t));
  return out;
}

StatusOr<std::unique_ptr<DynamicsSource>> MakeDynamicsSource(const std::string& name,
                                                             const NoisyLabelOptions& options) {
  if (name == kNoisyLabelsName) {
    if (Status s = ValidateNoisyLabelOptions(options); !s.ok()) return s;
    return std::unique_ptr<DynamicsSource>(new NoisyLabelSource(options));
  }
  if (name == kOracleLabelsName) return std::unique_ptr<DynamicsSource>(new OracleLabelSource());
  return InvalidArgumentError("measurement source: expected '" + std::string(kNoisyLabelsName) +
                              "' or '" + kOracleLabelsName + "', got '" + name + "'");
}

}  // namespace mapserver::eval
