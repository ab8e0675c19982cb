// Break point detection on a cell's stream of per-scan merged histograms (thesis ch. 7.3.2).
//
// A cell receives, per scan, one merged measurement Z^t: a histogram over
// {static, movable, moving, miss} built from all hits and misses of that scan (eq. 7.2-7.4,
// DESIGN §5.2). Whenever a scan is appended, the stream since the cell's last break point is
// searched for a new break (eq. 7.5-7.9); data before a break is discarded (ch. 7.3.3).
//
// The thesis keeps every scan since the last break. A server that runs for months cannot, so
// `BoundedSegment` keeps only the W most recent measurements plus running sums of the older
// part (DESIGN §5.5). Break candidates then lie in the window (and on the boundary between the
// older part and the window); the older part still enters every mean and sum exactly.
// `ReferenceSegment` keeps the whole history and exists to show that both agree
// (tests/core/mapping/break_points_test.cc).
//
// Everything here is pure computation on std types. Thread-safety: free functions are
// reentrant; the segment classes are plain values without internal locking.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <limits>
#include <optional>
#include <span>
#include <vector>

#include "common/dynamic_probabilities.h"
#include "common/status.h"

namespace mapserver::mapping {

// Bins of a merged histogram: the three dynamic object types, then the miss "type" of ch. 7.3.3.
inline constexpr size_t kNumBins = 4;
inline constexpr size_t kMissBin = 3;
using Histogram4 = std::array<float, kNumBins>;

// Entropy of a histogram in nats, eq. 7.7 with 0 * log 0 = 0. Entries are used as given (no
// renormalisation); negative entries count as 0.
float Entropy(const Histogram4& z);

// One per-scan merged measurement with its entropy cached (the entropy methods need it per
// measurement; computing it once on append keeps FindBreak free of per-measurement logs).
struct MergedMeasurement {
  Histogram4 z{};
  float entropy = 0.f;
};
MergedMeasurement MakeMerged(const Histogram4& z);

// ---------------------------------------------------------------------------------------------
// Per-scan merging (eq. 7.2-7.4)

enum class MergeMethod { kMean, kNormalizedProduct };

struct MeasurementModel {
  // ε_h: weight of each dynamic type in a miss, η(ε_h, ε_h, ε_h, 1) (ch. 7.3.3).
  float eps_hit = 0.02f;
  // ε_m: weight of the miss bin in a hit, η(p_static, p_movable, p_moving, ε_m).
  float eps_miss = 0.02f;
  // The thesis finds the mean more robust to mixed cells (ch. 7.4.4); it is the default.
  MergeMethod merge = MergeMethod::kMean;
};
// OK when both ε are finite and in (0, 1].
Status ValidateMeasurementModel(const MeasurementModel& model);

// What one cell collected from one scan. Sums rather than the measurements themselves, so the
// ray-tracing integrator can accumulate in O(1) memory per cell:
//   sum_p[k]     = Σ over hits of p_k                      (for the mean, eq. 7.2)
//   sum_log_p[k] = Σ over hits of log(max(p_k, kMinLogProbability))  (for the product, eq. 7.3)
// Each hit's p is assumed to sum to 1 (a valid DynamicProbabilities), so its η only depends on
// ε_m. Use AccumulateHit / AccumulateMiss to keep the two sums consistent.
struct ScanAccumulator {
  uint32_t hits = 0;
  uint32_t misses = 0;
  float sum_p[kNumDynamicTypes] = {0.f, 0.f, 0.f};
  float sum_log_p[kNumDynamicTypes] = {0.f, 0.f, 0.f};
};
// Floor applied to p before taking its log, so a network output of exactly 0 cannot turn the
// product into -inf for every later scan of the scan's cell.
inline constexpr float kMinLogProbability = 1e-6f;

void AccumulateHit(ScanAccumulator& acc, const DynamicProbabilities& p);
void AccumulateMiss(ScanAccumulator& acc);

// Z^t of one scan: the mean (eq. 7.2) or the normalised element-wise product (eq. 7.3-7.4) of
// the scan's single measurements, hits entering as η(p, ε_m) and misses as η(ε_h, ε_h, ε_h, 1).
// The product is evaluated in the log domain and normalised with the max subtracted, so any
// number of hits or misses gives a finite histogram summing to 1 (bins far below the largest
// become 0). An empty accumulator (no hit, no miss) has no measurement: the uniform histogram is
// returned, but callers should not append such a scan.
Histogram4 MergeScan(const ScanAccumulator& acc, const MeasurementModel& model);

// ---------------------------------------------------------------------------------------------
// Break detection (eq. 7.5-7.9)

enum class BreakMethod {
  kNone,
  // eq. 7.6 as printed: H(b) is the mean of the single-measurement entropies after b. It only
  // looks at how confident the measurements are, not at which type they support: online it
  // breaks exactly when the newest measurement's entropy is below the segment's mean entropy,
  // and it never breaks between two types measured with equal confidence.
  kEntropyMeanOfEntropies,
  // The text's reading ("the entropy of the distribution of dynamic object types in our
  // stream"): H(b) is the entropy of the mean histogram after b.
  kEntropyOfMean,
  // eq. 7.8-7.9 with the threshold P0.
  kProbabilistic,
};

// The better of the two entropy readings on the ch. 7.4.3 protocol (DESIGN §5.3): the entropy of
// the mean. It scores higher whenever a detection has to be at the change or next to it (τ <= 1).
// With τ = 2 the printed eq. 7.6 scores higher on noisy pools, but only because it breaks at about
// a third of all positions whatever the types, which a ±2 window rewards; it also misses every
// change between types of equal confidence (break_points_test.cc
// `EntropyOfMeanIsTheBetterReading`, `MeanOfEntropiesIsBlindToTypeChangesOfEqualConfidence`).
inline constexpr BreakMethod kDefaultEntropyMethod = BreakMethod::kEntropyOfMean;

struct BreakParams {
  // The thesis finds the probabilistic method superior once P0 is learned (ch. 7.4.3.1).
  BreakMethod method = BreakMethod::kProbabilistic;
  // Minimum "break probability" 1 - P_b that a break must exceed (kProbabilistic only).
  float p0 = 0.5f;
};
// OK when p0 is finite and in [0, 1].
Status ValidateBreakParams(const BreakParams& params);

// The part of a segment older than the window, as running sums in push order.
struct OlderSummary {
  uint32_t count = 0;
  std::array<double, kNumBins> sum_z{};
  double sum_entropy = 0;

  void Add(const MergedMeasurement& m);
};

// The most likely break of one method before any threshold: the window index where the new
// segment would start, and the method's value there (H(b) for the entropy methods, 1 - P_b for
// kProbabilistic).
struct BreakCandidate {
  size_t index = 0;
  double value = 0;
};

// Searches the stream older ++ window (window = the most recent measurements, in order, the last
// one just appended) for its most likely break. Candidates are window[1..] and, when
// older.count > 0, window[0] (the boundary between older part and window).
//  - Entropy methods: argmin_b H(b) over the candidates and the stream start (eq. 7.5); the start
//    means "no break" and wins ties, so nullopt is returned when no candidate is strictly lower.
//  - kProbabilistic: argmin_b P_b (eq. 7.8), earliest on ties, with P_b the L1 norm of the
//    element-wise product of the mean histograms before and after b (eq. 7.9); the candidate is
//    always returned when one exists, with value 1 - P_b, whatever P0.
//  - kNone: nullopt.
std::optional<BreakCandidate> FindBreakCandidate(const OlderSummary& older,
                                                 std::span<const MergedMeasurement> window,
                                                 BreakMethod method);

// The accepted break: the index i (1 <= i < window.size(), or i == 0 only when older.count > 0)
// such that the new segment starts at window[i], or nullopt.
// kProbabilistic accepts its candidate when 1 - P_b > P0. The thesis defines P0 as a minimum
// probability that "must be exceeded to be assumed a valid break point" (eq. 7.9) and reports
// that a higher P0 rejects more breaks (ch. 7.4.3.1); since P_b is the probability that before
// and after come from the same type, the quantity that must exceed P0 is 1 - P_b.
std::optional<size_t> FindBreak(const OlderSummary& older,
                                std::span<const MergedMeasurement> window,
                                const BreakParams& params);

// What one Push did.
struct PushResult {
  // Breaks found by this push; after each one the search was repeated on the data after it.
  uint32_t num_breaks = 0;
  // Stream index (count of pushes before the measurement) where the segment now starts; only
  // meaningful when num_breaks > 0.
  uint64_t last_break = 0;
  // This push's decisions are the same for every P0 in [p0_valid_lo, p0_valid_hi) (all P0 for
  // the entropy methods). Lets a P0 search reuse a whole run for every P0 in the intersection.
  double p0_valid_lo = -std::numeric_limits<double>::infinity();
  double p0_valid_hi = std::numeric_limits<double>::infinity();
};

// Window capacity for BoundedSegment: the smallest for which the bounded search predicts exactly
// the breaks of the unbounded one on the ch. 7.4.3 protocol streams of the tests (four streams of
// 30k noisy measurements; both entropy readings, P0 in {0.3, 0.5, 0.7}). The window has to cover
// the longest detection delay, which grows with P0 and with the stream length: 16 suffices for
// P0 <= 0.5, P0 = 0.7 needs 19 here (break_points_test.cc `BoundedEqualsReference`).
inline constexpr size_t kDefaultBreakWindow = 19;

// The segment of one cell since its last break, with bounded memory: the W most recent
// measurements plus an OlderSummary. One allocation at construction, none afterwards. O(W) time
// per push (times the number of breaks found by that push).
class BoundedSegment {
 public:
  // `window_capacity` >= 1 (asserted: a programmer invariant, configs are validated earlier).
  explicit BoundedSegment(const BreakParams& params, size_t window_capacity = kDefaultBreakWindow);

  // Appends the next merged measurement and splits the segment while a break is found.
  // If `breaks` is given, the stream index of every break found is appended to it.
  PushResult Push(const MergedMeasurement& m, std::vector<uint64_t>* breaks = nullptr);

  // Mean histogram since the last break (eq. 7.10); all zero before the first push.
  Histogram4 Mean() const;
  // Measurements since the last break (older part and window).
  uint64_t CountSinceBreak() const { return older_.count + window_size_; }
  // Stream index where the current segment starts (0 until the first break).
  uint64_t LastBreak() const { return num_pushed_ - CountSinceBreak(); }
  uint64_t NumPushed() const { return num_pushed_; }

  std::span<const MergedMeasurement> window() const { return {window_.data(), window_size_}; }
  const OlderSummary& older() const { return older_; }
  size_t window_capacity() const { return window_.size(); }
  const BreakParams& params() const { return params_; }

 private:
  BreakParams params_;
  std::vector<MergedMeasurement> window_;  // capacity slots, the first window_size_ in use
  size_t window_size_ = 0;
  OlderSummary older_;
  uint64_t num_pushed_ = 0;
};

// The thesis' unbounded segment: the whole history since the last break, all breaks searched
// over it. O(history) memory and time per push; for tests and evaluation only.
class ReferenceSegment {
 public:
  explicit ReferenceSegment(const BreakParams& params) : params_(params) {}

  PushResult Push(const MergedMeasurement& m, std::vector<uint64_t>* breaks = nullptr);

  Histogram4 Mean() const;
  uint64_t CountSinceBreak() const { return history_.size(); }
  uint64_t LastBreak() const { return num_pushed_ - history_.size(); }
  uint64_t NumPushed() const { return num_pushed_; }
  std::span<const MergedMeasurement> history() const { return history_; }

 private:
  BreakParams params_;
  std::vector<MergedMeasurement> history_;
  uint64_t num_pushed_ = 0;
};

}  // namespace mapserver::mapping
