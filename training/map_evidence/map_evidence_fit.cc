#include "training/map_evidence/map_evidence_fit.h"

#include <Eigen/Dense>
#include <chrono>
#include <cmath>

namespace mapserver::training {
namespace {

using mapping::kNumMapEvidenceFeatures;
constexpr int kF = static_cast<int>(kNumMapEvidenceFeatures);
constexpr int kParams = 2 * kF;
using Vec = Eigen::Matrix<double, kParams, 1>;
using Mat = Eigen::Matrix<double, kParams, kParams>;

// Log probabilities under parameters theta (weights of movable, then moving).
std::array<double, kNumDynamicTypes> Logits(const MapEvidenceSample& s, const Vec& theta) {
  std::array<double, kNumDynamicTypes> z = {
      std::log(std::max(double{s.estimate.p_static}, double{mapping::kMinLogProbability})),
      std::log(std::max(double{s.estimate.p_movable}, double{mapping::kMinLogProbability})),
      std::log(std::max(double{s.estimate.p_moving}, double{mapping::kMinLogProbability}))};
  if (s.evidence[mapping::kKnown] == 0.f) return z;  // FuseMapEvidence leaves such points alone
  for (int k = 0; k < 2; ++k) {
    for (int j = 0; j < kF; ++j) z[static_cast<size_t>(k + 1)] += theta[k * kF + j] * double{s.evidence[static_cast<size_t>(j)]};
  }
  return z;
}

std::array<double, kNumDynamicTypes> Softmax(const std::array<double, kNumDynamicTypes>& z) {
  const double top = std::max({z[0], z[1], z[2]});
  std::array<double, kNumDynamicTypes> p{};
  double sum = 0;
  for (size_t k = 0; k < kNumDynamicTypes; ++k) sum += (p[k] = std::exp(z[k] - top));
  for (double& v : p) v /= sum;
  return p;
}

double Loss(std::span<const MapEvidenceSample> samples, const Vec& theta, const MapEvidenceFitOptions& o,
            double weight_sum) {
  double loss = 0;
  for (const MapEvidenceSample& s : samples) {
    const auto p = Softmax(Logits(s, theta));
    const size_t y = static_cast<size_t>(s.truth);
    loss += o.class_weights[y] * -std::log(std::max(p[y], 1e-300));
  }
  return loss / weight_sum + 0.5 * o.l2 * theta.squaredNorm();
}

}  // namespace

StatusOr<mapping::MapEvidenceModel> FitMapEvidenceModel(std::span<const MapEvidenceSample> samples,
                                                        const MapEvidenceFitOptions& o, MapEvidenceFitReport* report) {
  std::array<size_t, kNumDynamicTypes> per_class{};
  double weight_sum = 0;
  for (const MapEvidenceSample& s : samples) {
    ++per_class[static_cast<size_t>(s.truth)];
    weight_sum += o.class_weights[static_cast<size_t>(s.truth)];
  }
  const int classes_present = (per_class[0] > 0) + (per_class[1] > 0) + (per_class[2] > 0);
  if (classes_present < 2 || weight_sum <= 0) {
    return InvalidArgumentError("map evidence fit: samples: need labelled points of at least two classes");
  }
  Vec theta = Vec::Zero();
  double loss = Loss(samples, theta, o, weight_sum);
  MapEvidenceFitReport r;
  r.samples = samples.size();
  r.loss_before = loss;
  for (int it = 0; it < o.max_iterations; ++it) {
    Vec g = Vec::Zero();
    Mat h = Mat::Zero();
    for (const MapEvidenceSample& s : samples) {
      if (s.evidence[mapping::kKnown] == 0.f) continue;  // no gradient: the weights do not touch it
      const auto p = Softmax(Logits(s, theta));
      const size_t y = static_cast<size_t>(s.truth);
      const double c = o.class_weights[y] / weight_sum;
      Eigen::Matrix<double, kF, 1> f;
      for (int j = 0; j < kF; ++j) f[j] = s.evidence[static_cast<size_t>(j)];
      const Eigen::Matrix<double, kF, kF> ff = f * f.transpose();
      for (int k = 0; k < 2; ++k) {
        const double pk = p[static_cast<size_t>(k + 1)];
        g.segment<kF>(k * kF) += c * (pk - (y == static_cast<size_t>(k + 1) ? 1.0 : 0.0)) * f;
        for (int l = 0; l < 2; ++l) {
          const double pl = p[static_cast<size_t>(l + 1)];
          h.block<kF, kF>(k * kF, l * kF) += c * pk * ((k == l ? 1.0 : 0.0) - pl) * ff;
        }
      }
    }
    g += o.l2 * theta;
    h += o.l2 * Mat::Identity();
    for (int k = 0; k < 2; ++k) {
      for (int j = 0; j < kF; ++j) {
        if (!o.fixed_zero[static_cast<size_t>(j)]) continue;
        const int a = k * kF + j;  // a fixed weight: no gradient, decoupled in the Hessian
        g[a] = 0;
        h.row(a).setZero();
        h.col(a).setZero();
        h(a, a) = 1;
      }
    }
    r.iterations = it + 1;
    if (g.norm() < 1e-9) break;
    const Vec step = h.ldlt().solve(-g);
    double alpha = 1.0;
    bool improved = false;
    for (int ls = 0; ls < 30; ++ls, alpha *= 0.5) {
      const Vec candidate = theta + alpha * step;
      const double l = Loss(samples, candidate, o, weight_sum);
      if (l < loss) {
        const double gain = loss - l;
        theta = candidate;
        loss = l;
        improved = gain > 1e-12;
        break;
      }
    }
    if (!improved) break;
  }
  r.loss_after = loss;
  if (report != nullptr) *report = r;
  mapping::MapEvidenceModel m;
  for (int k = 0; k < 2; ++k) {
    for (int j = 0; j < kF; ++j) m.weights[static_cast<size_t>(k)][static_cast<size_t>(j)] = static_cast<float>(theta[k * kF + j]);
  }
  return m;
}

Status RunMapAware(dynamics::DynamicsEstimator& estimator, std::span<const readers::LabelledScan> scans,
                   mapping::MultiClassMap& map, const mapping::MapEvidenceModel* fusion,
                   const std::function<void(const MapAwareScan&)>& visit, int free_radius_cells) {
  const int radius = fusion != nullptr ? fusion->free_radius_cells : free_radius_cells;
  using Clock = std::chrono::steady_clock;
  const auto ms_since = [](Clock::time_point t0) {
    return std::chrono::duration<double, std::milli>(Clock::now() - t0).count();
  };
  std::vector<mapping::MapEvidence> evidence;
  std::vector<DynamicProbabilities> integrated;
  for (size_t i = 0; i < scans.size(); ++i) {
    const readers::LabelledScan& s = scans[i];
    dynamics::DynamicsFrame frame{s.points_sensor, s.T_map_sensor, s.has_pose, s.timestamp_s};
    auto t0 = Clock::now();
    auto estimate = estimator.Estimate(frame);
    if (!estimate.ok()) return estimate.status();
    MapAwareScan v;
    v.index = i;
    v.estimate_ms = ms_since(t0);
    t0 = Clock::now();
    if (s.has_pose && map.scan_count() > 0) {
      evidence = mapping::ReadMapEvidence(map, s.points_sensor, s.T_map_sensor, radius);
    } else {
      evidence.assign(s.points_sensor.size(), mapping::MapEvidence{});
    }
    integrated = *estimate;
    if (fusion != nullptr) mapping::FuseMapEvidence(*fusion, evidence, integrated);
    v.evidence_ms = ms_since(t0);
    v.estimate = *estimate;
    v.evidence = evidence;
    v.integrated = integrated;
    visit(v);
    if (!s.has_pose) continue;
    mapping::ScanInput in;
    in.points_sensor = s.points_sensor;
    in.probabilities = integrated;
    in.T_map_sensor = s.T_map_sensor;
    map.Integrate(in);
  }
  return Status::Ok();
}

}  // namespace mapserver::training
