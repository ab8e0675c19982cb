#include "server/core/mapping/break_points.h"

#include <algorithm>
#include <cassert>
#include <cmath>
#include <string>

namespace mapserver::mapping {
namespace {

using Sums = std::array<double, kNumBins>;

// Two values of a method closer than this are a tie. Measurements are floats (about 7 digits), so
// histograms that are equal but for rounding, e.g. one merged from 3 and one from 5 equal hits,
// differ by an ulp or two and their entropies by ~1e-7; that is no change of the cell. Genuine
// differences are orders of magnitude larger (values are in [0, ln 4]).
constexpr double kTieTolerance = 1e-6;

double EntropyOfMean(const Sums& sum, double count) {
  double h = 0.0;
  for (double s : sum) {
    const double p = s / count;
    if (p > 0.0) h -= p * std::log(p);
  }
  return h;
}

bool IsEntropyMethod(BreakMethod method) {
  return method == BreakMethod::kEntropyMeanOfEntropies || method == BreakMethod::kEntropyOfMean;
}

void AddTo(Sums& sum, const Histogram4& z) {
  for (size_t k = 0; k < kNumBins; ++k) sum[k] += static_cast<double>(z[k]);
}

}  // namespace

float Entropy(const Histogram4& z) {
  double h = 0.0;
  for (float v : z) {
    if (v > 0.f) {
      const double p = static_cast<double>(v);
      h -= p * std::log(p);
    }
  }
  return static_cast<float>(h);
}

MergedMeasurement MakeMerged(const Histogram4& z) { return {z, Entropy(z)}; }

Status ValidateMeasurementModel(const MeasurementModel& model) {
  const auto check = [](const char* name, float eps) {
    if (std::isfinite(eps) && eps > 0.f && eps <= 1.f) return Status::Ok();
    return InvalidArgumentError(std::string("measurement model: ") + name +
                                " must be in (0, 1], got " + std::to_string(eps));
  };
  if (Status s = check("eps_hit", model.eps_hit); !s.ok()) return s;
  return check("eps_miss", model.eps_miss);
}

Status ValidateBreakParams(const BreakParams& params) {
  if (!std::isfinite(params.p0) || params.p0 < 0.f || params.p0 > 1.f) {
    return InvalidArgumentError("break params: p0 must be in [0, 1], got " + std::to_string(params.p0));
  }
  return Status::Ok();
}

void AccumulateHit(ScanAccumulator& acc, const DynamicProbabilities& p) {
  const float v[kNumDynamicTypes] = {p.p_static, p.p_movable, p.p_moving};
  ++acc.hits;
  for (size_t k = 0; k < static_cast<size_t>(kNumDynamicTypes); ++k) {
    acc.sum_p[k] += v[k];
    acc.sum_log_p[k] += std::log(std::max(v[k], kMinLogProbability));
  }
}

void AccumulateMiss(ScanAccumulator& acc) { ++acc.misses; }

Histogram4 MergeScan(const ScanAccumulator& acc, const MeasurementModel& model) {
  const double hits = acc.hits;
  const double misses = acc.misses;
  if (acc.hits + acc.misses == 0) return {0.25f, 0.25f, 0.25f, 0.25f};
  const double eps_h = static_cast<double>(model.eps_hit);
  const double eps_m = static_cast<double>(model.eps_miss);

  Sums z{};
  switch (model.merge) {
    case MergeMethod::kMean: {
      // eq. 7.2 from sums: a hit is (p, ε_m) / (1 + ε_m), a miss (ε_h, ε_h, ε_h, 1) / (1 + 3 ε_h).
      const double hit_scale = 1.0 / (1.0 + eps_m);
      const double miss_scale = 1.0 / (1.0 + 3.0 * eps_h);
      for (size_t k = 0; k < 3; ++k) {
        z[k] = static_cast<double>(acc.sum_p[k]) * hit_scale + misses * eps_h * miss_scale;
      }
      z[kMissBin] = hits * eps_m * hit_scale + misses * miss_scale;
      break;
    }
    case MergeMethod::kNormalizedProduct: {
      // eq. 7.3 in logs. The per-measurement η factors are common to all bins and cancel in the
      // normalisation of eq. 7.4, which leaves Π p_k · ε_h^misses and ε_m^hits.
      Sums log_z{};
      for (size_t k = 0; k < 3; ++k) {
        log_z[k] = static_cast<double>(acc.sum_log_p[k]) + misses * std::log(eps_h);
      }
      log_z[kMissBin] = hits * std::log(eps_m);
      const double max_log = *std::max_element(log_z.begin(), log_z.end());
      for (size_t k = 0; k < kNumBins; ++k) z[k] = std::exp(log_z[k] - max_log);
      break;
    }
  }
  // Normalise by the actual total: it is 1 (mean) up to the rounding of the float sums, and the
  // product needs it anyway (eq. 7.4).
  double total = 0.0;
  for (double v : z) total += v;
  Histogram4 out{};
  for (size_t k = 0; k < kNumBins; ++k) out[k] = static_cast<float>(z[k] / total);
  return out;
}

void OlderSummary::Add(const MergedMeasurement& m) {
  ++count;
  AddTo(sum_z, m.z);
  sum_entropy += static_cast<double>(m.entropy);
}

std::optional<BreakCandidate> FindBreakCandidate(const OlderSummary& older,
                                                 std::span<const MergedMeasurement> window,
                                                 BreakMethod method) {
  const size_t n = window.size();
  if (method == BreakMethod::kNone || n == 0) return std::nullopt;
  // Smallest window index that may start a new segment: window[0] only when something is older.
  const size_t first = older.count > 0 ? 0 : 1;
  if (first >= n) return std::nullopt;

  // Totals in push order, so that the sums are bit for bit those of an unbounded history.
  Sums total = older.sum_z;
  double total_h = older.sum_entropy;
  for (const MergedMeasurement& m : window) {
    AddTo(total, m.z);
    total_h += static_cast<double>(m.entropy);
  }
  const double count = static_cast<double>(older.count) + static_cast<double>(n);

  // Scanned from the newest candidate back, so the part after b is an exact short sum and the
  // long part before b is total minus it. `cost` is minimised: H(b), or P_b. Ties go to the
  // earlier candidate (the one met later in this loop).
  Sums after{};
  double after_h = 0.0;
  double best_cost = std::numeric_limits<double>::infinity();
  size_t best = n;
  for (size_t i = n; i-- > first;) {
    AddTo(after, window[i].z);
    after_h += static_cast<double>(window[i].entropy);
    const double count_after = static_cast<double>(n - i);
    double cost = 0.0;
    switch (method) {
      case BreakMethod::kEntropyMeanOfEntropies:  // eq. 7.6
        cost = after_h / count_after;
        break;
      case BreakMethod::kEntropyOfMean:
        cost = EntropyOfMean(after, count_after);
        break;
      case BreakMethod::kProbabilistic: {  // eq. 7.8-7.9
        const double count_before = count - count_after;
        double dot = 0.0;
        for (size_t k = 0; k < kNumBins; ++k) dot += (total[k] - after[k]) * after[k];
        cost = dot / (count_before * count_after);
        break;
      }
      case BreakMethod::kNone:
        return std::nullopt;
    }
    if (cost <= best_cost + kTieTolerance) {
      best_cost = cost;
      best = i;
    }
  }

  if (IsEntropyMethod(method)) {
    // The stream start is the "no break" candidate of eq. 7.5 and wins ties.
    const double start_cost = method == BreakMethod::kEntropyMeanOfEntropies
                                  ? total_h / count
                                  : EntropyOfMean(total, count);
    if (!(best_cost < start_cost - kTieTolerance)) return std::nullopt;
    return BreakCandidate{best, best_cost};
  }
  return BreakCandidate{best, 1.0 - best_cost};
}

namespace {

// Entropy candidates are breaks already (strictly below the stream start); a probabilistic one
// must exceed P0 (see FindBreak in the header for this reading of eq. 7.9).
bool Accepted(const BreakCandidate& candidate, const BreakParams& params) {
  return params.method != BreakMethod::kProbabilistic ||
         candidate.value > static_cast<double>(params.p0);
}

// One round of the split loop shared by both segment kinds: finds the next break of `segment`,
// records the P0 range over which the decision holds, and returns the accepted index.
std::optional<size_t> NextBreak(const OlderSummary& older, std::span<const MergedMeasurement> segment,
                                const BreakParams& params, PushResult& result) {
  const auto candidate = FindBreakCandidate(older, segment, params.method);
  if (!candidate) return std::nullopt;
  const bool accepted = Accepted(*candidate, params);
  if (params.method == BreakMethod::kProbabilistic) {
    // Accepted while P0 < value, rejected while P0 >= value.
    if (accepted) {
      result.p0_valid_hi = std::min(result.p0_valid_hi, candidate->value);
    } else {
      result.p0_valid_lo = std::max(result.p0_valid_lo, candidate->value);
    }
  }
  if (!accepted) return std::nullopt;
  return candidate->index;
}

}  // namespace

std::optional<size_t> FindBreak(const OlderSummary& older,
                                std::span<const MergedMeasurement> window,
                                const BreakParams& params) {
  const auto candidate = FindBreakCandidate(older, window, params.method);
  if (!candidate || !Accepted(*candidate, params)) return std::nullopt;
  return candidate->index;
}

BoundedSegment::BoundedSegment(const BreakParams& params, size_t window_capacity)
    : params_(params), window_(window_capacity) {
  assert(window_capacity >= 1);
}

PushResult BoundedSegment::Push(const MergedMeasurement& m, std::vector<uint64_t>* breaks) {
  ++num_pushed_;
  if (window_size_ == window_.size()) {
    older_.Add(window_[0]);
    std::copy(window_.begin() + 1, window_.end(), window_.begin());
    --window_size_;
  }
  window_[window_size_++] = m;

  PushResult result;
  while (const auto index = NextBreak(older_, window(), params_, result)) {
    const size_t i = *index;
    older_ = OlderSummary{};
    const auto begin = window_.begin() + static_cast<std::ptrdiff_t>(i);
    std::copy(begin, window_.begin() + static_cast<std::ptrdiff_t>(window_size_), window_.begin());
    window_size_ -= i;
    ++result.num_breaks;
    result.last_break = LastBreak();
    if (breaks != nullptr) breaks->push_back(result.last_break);
  }
  return result;
}

Histogram4 BoundedSegment::Mean() const {
  Sums sum = older_.sum_z;
  for (const MergedMeasurement& m : window()) AddTo(sum, m.z);
  const double count = static_cast<double>(CountSinceBreak());
  Histogram4 mean{};
  if (count == 0.0) return mean;
  for (size_t k = 0; k < kNumBins; ++k) mean[k] = static_cast<float>(sum[k] / count);
  return mean;
}

PushResult ReferenceSegment::Push(const MergedMeasurement& m, std::vector<uint64_t>* breaks) {
  ++num_pushed_;
  history_.push_back(m);
  PushResult result;
  while (const auto index = NextBreak(OlderSummary{}, history_, params_, result)) {
    history_.erase(history_.begin(), history_.begin() + static_cast<std::ptrdiff_t>(*index));
    ++result.num_breaks;
    result.last_break = LastBreak();
    if (breaks != nullptr) breaks->push_back(result.last_break);
  }
  return result;
}

Histogram4 ReferenceSegment::Mean() const {
  Sums sum{};
  for (const MergedMeasurement& m : history_) AddTo(sum, m.z);
  Histogram4 mean{};
  if (history_.empty()) return mean;
  for (size_t k = 0; k < kNumBins; ++k) {
    mean[k] = static_cast<float>(sum[k] / static_cast<double>(history_.size()));
  }
  return mean;
}

}  // namespace mapserver::mapping
