// Evaluation of break point detection with the protocol of thesis ch. 7.4.3: artificial streams
// of measurements drawn from per-label pools, the 3x3 result table R, the score of eq. 7.15-7.16
// and the search for P0 of ch. 7.4.3.1.
//
// Pure computation, deterministic for a given seed (std::mt19937_64 bits, our own conversions, so
// results do not depend on the standard library's distributions). Thread-safety: free functions
// are reentrant; ProbabilisticScorer is not thread-safe (it caches).
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <functional>
#include <map>
#include <span>
#include <vector>

#include "common/dynamic_probabilities.h"
#include "server/core/mapping/break_points.h"
#include "common/status.h"

namespace mapserver::mapping {

// Ground-truth labels are DynamicType values as ints: 0 static, 1 movable, 2 moving.
inline constexpr int kNumLabels = kNumDynamicTypes;

// One pool of measurements per ground-truth label, indexed by label. Each entry is a histogram of
// the dynamic object probabilities with miss = 0 (ch. 7.4.3 samples single measurements).
using LabelPools = std::array<std::vector<Histogram4>, kNumLabels>;

// Synthetic stand-in for the KITTI pools of Fig. 7.6: Dirichlet histograms; a measurement of label
// L has its argmax at L with probability `correct_fraction`, otherwise at one of the two other
// types (uniformly), so correct_fraction = 1 gives the "filtered data" of Table 7.2b.
struct SyntheticPoolOptions {
  size_t size_per_label = 10000;
  double correct_fraction = 0.8;
  double concentration_argmax = 4.0;  // Dirichlet parameter of the bin that is the argmax
  double concentration_other = 1.0;   // of the two other bins
  uint64_t seed = 1;
};
StatusOr<LabelPools> MakeSyntheticPools(const SyntheticPoolOptions& options);

struct StreamOptions {
  size_t num_measurements = 30000;
  // Segment lengths are uniform in [min, max]; the last segment is cut at num_measurements.
  size_t min_segment_length = 5;
  size_t max_segment_length = 40;
  uint64_t seed = 1;
};

// Labels of a stream of random segments: the first label uniform, each next one uniform among
// the two others. InvalidArgument when min_segment_length is 0 or above max_segment_length.
StatusOr<std::vector<int>> MakeLabelStream(const StreamOptions& options);

struct ProtocolStream {
  std::vector<MergedMeasurement> measurements;
  std::vector<int> labels;       // ground truth per measurement
  std::vector<uint64_t> changes; // true change positions: t with labels[t] != labels[t - 1]
};

// MakeLabelStream, then each measurement drawn from its label's pool, going through each pool in
// a random order (reshuffled when used up). InvalidArgument for bad options or an empty pool.
StatusOr<ProtocolStream> MakeProtocolStream(const LabelPools& pools, const StreamOptions& options);

struct ProtocolParams {
  BreakParams detector;
  size_t window_capacity = kDefaultBreakWindow;
  // Run ReferenceSegment (whole history) instead of BoundedSegment.
  bool use_reference = false;
  // τ: a predicted break within ±τ positions of a true change detects it (one to one).
  uint64_t tolerance = 2;
};

struct Detections {
  // Stream indices where a predicted new segment starts, increasing.
  std::vector<uint64_t> breaks;
  // The same breaks are predicted for every P0 in [p0_valid_lo, p0_valid_hi).
  double p0_valid_lo = 0;
  double p0_valid_hi = 0;
};
// Runs one segment online over the stream, as a cell would over its scans.
Detections DetectBreaks(std::span<const MergedMeasurement> stream, const ProtocolParams& params);

// The result table of ch. 7.4.3, rows the label before, columns the label after:
//  - r[L][L'], L != L': fraction of true changes L -> L' detected (matched one to one by a
//    predicted break within ±τ; predictions and changes are matched greedily in stream order,
//    which is a maximum matching for equal-width windows);
//  - r[L][L]: fraction of same-label positions (t - 1, t both labelled L) at which an unmatched
//    break was predicted.
// count[L][L'] is the denominator of r[L][L']; r is NaN where it is 0.
struct ResultTable {
  std::array<std::array<double, kNumLabels>, kNumLabels> r{};
  std::array<std::array<uint64_t, kNumLabels>, kNumLabels> count{};
};
ResultTable MakeResultTable(std::span<const int> labels, std::span<const uint64_t> predicted,
                            uint64_t tolerance);
ResultTable RunProtocol(const ProtocolStream& stream, const ProtocolParams& params);

// eq. 7.15-7.16: the mean over the table of R off the diagonal and 1 - R on it; cells without any
// event to count (count 0) are left out of the mean. 1 for a perfect detector.
double Score(const ResultTable& table);

// Score of kProbabilistic as a function of P0 on one stream, for LearnP0 and linear scans. Each
// run also yields the P0 interval over which it would predict the same breaks, so a query inside
// a known interval costs a map lookup instead of a run. `stream` must outlive the scorer.
class ProbabilisticScorer {
 public:
  // params.detector.method is set to kProbabilistic; its p0 is replaced by each query.
  ProbabilisticScorer(const ProtocolStream& stream, ProtocolParams params);

  // Score at P0 = p0 (rounded to float, as BreakParams holds it).
  double operator()(double p0);
  size_t num_runs() const { return num_runs_; }

 private:
  struct Interval {
    double hi;
    double score;
  };
  const ProtocolStream& stream_;
  ProtocolParams params_;
  std::map<double, Interval> known_;  // keyed by the interval's lower end; intervals are disjoint
  size_t num_runs_ = 0;
};

struct P0SearchStep {
  int restart = 0;
  int iteration = 0;  // 0: the sampled start
  double p0 = 0;      // current P0 after this iteration
  double score = 0;
  double delta = 0;   // distance of the two probes used in the next iteration
};
struct P0SearchResult {
  double p0 = 0;
  double score = 0;
  std::vector<P0SearchStep> trace;  // every iteration of every restart, in order
};

// The gradient-style search of ch. 7.4.3.1: each restart samples P0 in [0, 1], probes the score
// at P0 ± δ (clamped to [0, 1]), moves to the better probe when it beats the current score,
// otherwise halves δ; it ends after `stable_iterations` iterations without a move. Returns the
// best P0 over all restarts (the first found on equal scores).
P0SearchResult LearnP0(const std::function<double(double)>& score_of_p0, uint64_t seed,
                       int restarts = 100, int stable_iterations = 25, double initial_delta = 0.1);

}  // namespace mapserver::mapping
