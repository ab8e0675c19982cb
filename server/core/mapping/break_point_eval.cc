#include "server/core/mapping/break_point_eval.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <numbers>
#include <random>
#include <string>
#include <utility>

namespace mapserver::mapping {
namespace {

// Random numbers from the standard-specified mt19937_64 sequence with conversions of our own, so
// a seed gives the same streams with every standard library.
class Rng {
 public:
  explicit Rng(uint64_t seed) : engine_(seed) {}

  // Uniform in [0, 1).
  double Uniform() { return static_cast<double>(engine_() >> 11) * 0x1.0p-53; }

  // Uniform in [0, n), n > 0, without modulo bias.
  uint64_t Index(uint64_t n) {
    const uint64_t threshold = (0 - n) % n;  // 2^64 mod n
    for (;;) {
      const uint64_t x = engine_();
      if (x >= threshold) return x % n;
    }
  }

  double Normal() {
    const double u1 = 1.0 - Uniform();  // (0, 1]
    const double u2 = Uniform();
    return std::sqrt(-2.0 * std::log(u1)) * std::cos(2.0 * std::numbers::pi * u2);
  }

  // Gamma(shape, 1) by Marsaglia and Tsang (2000); shape < 1 through Gamma(shape + 1) U^(1/shape).
  double Gamma(double shape) {
    if (shape < 1.0) return Gamma(shape + 1.0) * std::pow(1.0 - Uniform(), 1.0 / shape);
    const double d = shape - 1.0 / 3.0;
    const double c = 1.0 / std::sqrt(9.0 * d);
    for (;;) {
      const double x = Normal();
      double v = 1.0 + c * x;
      if (v <= 0.0) continue;
      v = v * v * v;
      const double u = 1.0 - Uniform();
      if (std::log(u) < 0.5 * x * x + d - d * v + d * std::log(v)) return d * v;
    }
  }

  template <typename T>
  void Shuffle(std::vector<T>& v) {
    for (size_t i = v.size(); i > 1; --i) std::swap(v[i - 1], v[Index(i)]);
  }

 private:
  std::mt19937_64 engine_;
};

int OtherLabel(int label, Rng& rng) {
  // One of the two labels other than `label`, uniformly.
  return (label + 1 + static_cast<int>(rng.Index(2))) % kNumLabels;
}

size_t StrictArgmax(const Histogram4& z) {
  size_t best = 0;
  for (size_t k = 1; k < static_cast<size_t>(kNumLabels); ++k) {
    if (z[k] > z[best]) best = k;
  }
  return best;
}

Status ValidateStreamOptions(const StreamOptions& options) {
  if (options.min_segment_length == 0 || options.min_segment_length > options.max_segment_length) {
    return InvalidArgumentError("stream options: need 1 <= min_segment_length <= max_segment_length, got [" +
                                std::to_string(options.min_segment_length) + ", " +
                                std::to_string(options.max_segment_length) + "]");
  }
  return Status::Ok();
}

std::vector<int> LabelStream(const StreamOptions& options, Rng& rng) {
  std::vector<int> labels;
  labels.reserve(options.num_measurements);
  const uint64_t length_range = options.max_segment_length - options.min_segment_length + 1;
  int label = static_cast<int>(rng.Index(kNumLabels));
  while (labels.size() < options.num_measurements) {
    const size_t length = options.min_segment_length + rng.Index(length_range);
    const size_t end = std::min(options.num_measurements, labels.size() + length);
    labels.resize(end, label);
    label = OtherLabel(label, rng);
  }
  return labels;
}

}  // namespace

StatusOr<LabelPools> MakeSyntheticPools(const SyntheticPoolOptions& options) {
  if (!(options.correct_fraction >= 0.0 && options.correct_fraction <= 1.0) ||
      !(options.concentration_argmax > 0.0) || !(options.concentration_other > 0.0) ||
      !std::isfinite(options.concentration_argmax) || !std::isfinite(options.concentration_other)) {
    return InvalidArgumentError(
        "synthetic pools: need correct_fraction in [0, 1] and finite positive concentrations");
  }
  Rng rng(options.seed);
  LabelPools pools;
  for (int label = 0; label < kNumLabels; ++label) {
    auto& pool = pools[static_cast<size_t>(label)];
    pool.reserve(options.size_per_label);
    while (pool.size() < options.size_per_label) {
      const int argmax = rng.Uniform() < options.correct_fraction ? label : OtherLabel(label, rng);
      // Dirichlet sample, redrawn until its argmax is the chosen one.
      Histogram4 z{};
      do {
        double sum = 0.0;
        std::array<double, kNumLabels> g{};
        for (int k = 0; k < kNumLabels; ++k) {
          g[static_cast<size_t>(k)] = rng.Gamma(k == argmax ? options.concentration_argmax
                                                            : options.concentration_other);
          sum += g[static_cast<size_t>(k)];
        }
        for (size_t k = 0; k < static_cast<size_t>(kNumLabels); ++k) {
          z[k] = static_cast<float>(g[k] / sum);
        }
      } while (StrictArgmax(z) != static_cast<size_t>(argmax));
      pool.push_back(z);
    }
  }
  return pools;
}

StatusOr<std::vector<int>> MakeLabelStream(const StreamOptions& options) {
  if (Status s = ValidateStreamOptions(options); !s.ok()) return s;
  Rng rng(options.seed);
  return LabelStream(options, rng);
}

StatusOr<ProtocolStream> MakeProtocolStream(const LabelPools& pools, const StreamOptions& options) {
  if (Status s = ValidateStreamOptions(options); !s.ok()) return s;
  for (const auto& pool : pools) {
    if (pool.empty()) return InvalidArgumentError("protocol stream: every label needs a non-empty pool");
  }
  Rng rng(options.seed);
  ProtocolStream stream;
  stream.labels = LabelStream(options, rng);

  std::array<std::vector<size_t>, kNumLabels> order;
  std::array<size_t, kNumLabels> next{};
  for (size_t l = 0; l < order.size(); ++l) {
    order[l].resize(pools[l].size());
    for (size_t i = 0; i < order[l].size(); ++i) order[l][i] = i;
    rng.Shuffle(order[l]);
  }
  stream.measurements.reserve(stream.labels.size());
  for (size_t t = 0; t < stream.labels.size(); ++t) {
    const auto l = static_cast<size_t>(stream.labels[t]);
    if (next[l] == order[l].size()) {
      rng.Shuffle(order[l]);
      next[l] = 0;
    }
    stream.measurements.push_back(MakeMerged(pools[l][order[l][next[l]++]]));
    if (t > 0 && stream.labels[t] != stream.labels[t - 1]) stream.changes.push_back(t);
  }
  return stream;
}

Detections DetectBreaks(std::span<const MergedMeasurement> stream, const ProtocolParams& params) {
  Detections out;
  out.p0_valid_lo = -std::numeric_limits<double>::infinity();
  out.p0_valid_hi = std::numeric_limits<double>::infinity();
  const auto run = [&](auto& segment) {
    for (const MergedMeasurement& m : stream) {
      const PushResult r = segment.Push(m, &out.breaks);
      out.p0_valid_lo = std::max(out.p0_valid_lo, r.p0_valid_lo);
      out.p0_valid_hi = std::min(out.p0_valid_hi, r.p0_valid_hi);
    }
  };
  if (params.use_reference) {
    ReferenceSegment segment(params.detector);
    run(segment);
  } else {
    BoundedSegment segment(params.detector, params.window_capacity);
    run(segment);
  }
  return out;
}

ResultTable MakeResultTable(std::span<const int> labels, std::span<const uint64_t> predicted,
                            uint64_t tolerance) {
  ResultTable table;
  std::array<std::array<uint64_t, kNumLabels>, kNumLabels> hits{};
  const auto label_at = [&](uint64_t t) { return static_cast<size_t>(labels[t]); };

  // Same-label opportunities and true changes.
  std::vector<uint64_t> changes;
  for (uint64_t t = 1; t < labels.size(); ++t) {
    ++table.count[label_at(t - 1)][label_at(t)];
    if (labels[t] != labels[t - 1]) changes.push_back(t);
  }

  // Greedy one-to-one matching in stream order; `matched` marks predictions used by a change.
  std::vector<bool> matched(predicted.size(), false);
  size_t j = 0;
  for (uint64_t c : changes) {
    while (j < predicted.size() && predicted[j] + tolerance < c) ++j;
    if (j < predicted.size() && predicted[j] <= c + tolerance) {
      matched[j] = true;
      ++hits[label_at(c - 1)][label_at(c)];
      ++j;
    }
  }
  for (size_t i = 0; i < predicted.size(); ++i) {
    const uint64_t t = predicted[i];
    if (matched[i] || t == 0 || t >= labels.size()) continue;
    if (labels[t] == labels[t - 1]) ++hits[label_at(t)][label_at(t)];
  }

  for (size_t a = 0; a < static_cast<size_t>(kNumLabels); ++a) {
    for (size_t b = 0; b < static_cast<size_t>(kNumLabels); ++b) {
      table.r[a][b] = table.count[a][b] == 0
                          ? std::numeric_limits<double>::quiet_NaN()
                          : static_cast<double>(hits[a][b]) / static_cast<double>(table.count[a][b]);
    }
  }
  return table;
}

ResultTable RunProtocol(const ProtocolStream& stream, const ProtocolParams& params) {
  const Detections d = DetectBreaks(stream.measurements, params);
  return MakeResultTable(stream.labels, d.breaks, params.tolerance);
}

double Score(const ResultTable& table) {
  double sum = 0.0;
  int cells = 0;
  for (size_t a = 0; a < static_cast<size_t>(kNumLabels); ++a) {
    for (size_t b = 0; b < static_cast<size_t>(kNumLabels); ++b) {
      if (table.count[a][b] == 0) continue;
      sum += a == b ? 1.0 - table.r[a][b] : table.r[a][b];  // eq. 7.16
      ++cells;
    }
  }
  return cells == 0 ? 0.0 : sum / cells;  // eq. 7.15 when all nine cells are present
}

ProbabilisticScorer::ProbabilisticScorer(const ProtocolStream& stream, ProtocolParams params)
    : stream_(stream), params_(std::move(params)) {
  params_.detector.method = BreakMethod::kProbabilistic;
}

double ProbabilisticScorer::operator()(double p0) {
  const float p0_float = static_cast<float>(p0);
  const double query = static_cast<double>(p0_float);
  auto it = known_.upper_bound(query);
  if (it != known_.begin()) {
    --it;
    if (query < it->second.hi) return it->second.score;
  }
  params_.detector.p0 = p0_float;
  const Detections d = DetectBreaks(stream_.measurements, params_);
  const double score = Score(MakeResultTable(stream_.labels, d.breaks, params_.tolerance));
  ++num_runs_;
  known_[d.p0_valid_lo] = Interval{d.p0_valid_hi, score};
  return score;
}

P0SearchResult LearnP0(const std::function<double(double)>& score_of_p0, uint64_t seed,
                       int restarts, int stable_iterations, double initial_delta) {
  Rng rng(seed);
  P0SearchResult result;
  result.score = -std::numeric_limits<double>::infinity();
  const auto clamp01 = [](double v) { return std::clamp(v, 0.0, 1.0); };
  for (int restart = 0; restart < restarts; ++restart) {
    double p0 = rng.Uniform();
    double score = score_of_p0(p0);
    double delta = initial_delta;
    int iteration = 0;
    result.trace.push_back({restart, iteration, p0, score, delta});
    for (int unchanged = 0; unchanged < stable_iterations;) {
      const double below = clamp01(p0 - delta);
      const double above = clamp01(p0 + delta);
      const double score_below = score_of_p0(below);
      const double score_above = score_of_p0(above);
      if (std::max(score_below, score_above) > score) {
        // Move to the side the score rises towards (the lower one on a tie).
        const bool up = score_above > score_below;
        p0 = up ? above : below;
        score = up ? score_above : score_below;
        unchanged = 0;
      } else {
        delta *= 0.5;
        ++unchanged;
      }
      result.trace.push_back({restart, ++iteration, p0, score, delta});
    }
    if (score > result.score) {
      result.score = score;
      result.p0 = p0;
    }
  }
  return result;
}

}  // namespace mapserver::mapping
