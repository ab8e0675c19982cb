// The break point protocol of thesis ch. 7.4.3 on pools of REAL labelled points: per ground-truth
// type, measurements sampled from labelled points of the scans (their histograms from the
// measurement source), artificial streams by MakeProtocolStream, P0 learned on a training stream
// (ch. 7.4.3.1), result tables and scores (eq. 7.15) on a test stream.
//
// Thread-safety: free functions, reentrant; RunBreakpoints uses up to `threads` worker threads.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <nlohmann/json.hpp>
#include <span>
#include <string>
#include <vector>

#include "server/core/mapping/break_point_eval.h"
#include "tests/eval/eval_scans.h"

namespace mapserver::eval {

// How a single measurement becomes a protocol histogram.
enum class PoolMode {
  // (p_static, p_movable, p_moving, 0), as the ch. 7.4.3 protocol samples single measurements.
  kTypes,
  // eta(p_static, p_movable, p_moving, eps_m): a hit as the map merges it (eq. 7.2, DESIGN §5.2),
  // so the miss bin holds eps_m, as for the P0 the thesis used for mapping (ch. 7.4.5).
  kTypesAndMiss,
};
const char* PoolModeName(PoolMode mode);

struct PoolOptions {
  size_t per_type = 10000;
  // Keep only measurements whose argmax is their label (Table 7.2b / 7.3b).
  bool filtered = false;
  PoolMode mode = PoolMode::kTypes;
  mapping::MeasurementModel measurement;  // eps_m for kTypesAndMiss
  uint64_t seed = 1;
};

struct SampledPools {
  mapping::LabelPools pools;
  std::array<size_t, mapping::kNumLabels> available{};  // labelled (and, filtered, correct) points
  std::array<size_t, mapping::kNumLabels> used{};       // min(available, per_type)
};

// Samples, per type, up to per_type of the labelled points of `scans` without replacement
// (uniformly over all of them). Each scan must have its probabilities (ApplySource).
SampledPools SamplePools(std::span<const LabelledScan> scans, const PoolOptions& options);

struct BreakpointsOptions {
  size_t train_scans = 70;        // the first train_scans scans train, the rest test
  size_t train_per_type = 40000;  // ch. 7.4.3.1: "around 40,000 measurements of each type"
  size_t test_per_type = 10000;   // ch. 7.4.3: three sets of 10,000
  size_t test_stream_length = 30000;
  size_t train_stream_length = 0;  // 0: the sum of the training pool sizes
  int restarts = 100;              // ch. 7.4.3.1
  int stable_iterations = 25;
  int linear_scan_steps = 100;  // Fig. 7.7's linear evaluation of P0 on the training stream; 0: none
  std::vector<PoolMode> modes{PoolMode::kTypes, PoolMode::kTypesAndMiss};
  mapping::ProtocolParams protocol;  // window, tolerance τ (defaults of break_point_eval.h)
  mapping::MeasurementModel measurement;
  uint64_t seed = 1;
  int threads = 2;  // variants run in parallel
};

// The P0 learned for one variant (mode x all/filtered).
struct LearnedP0 {
  double p0 = 0.5;
  double train_score = 0.0;
};

// Runs the whole protocol: for every mode, "all_data" and "filtered", learns P0 on the training
// stream and evaluates entropy (both readings of eq. 7.6) and probabilistic splitting on the test
// stream. Returns the JSON section; `mapping_p0` (optional) gets the P0 of kTypesAndMiss, all
// data (kTypes if that mode was not run), the one the mapping evaluation uses.
// INVALID_ARGUMENT when a pool is empty or train_scans leaves no test scan.
StatusOr<nlohmann::json> RunBreakpoints(std::span<const LabelledScan> scans,
                                        const BreakpointsOptions& options,
                                        LearnedP0* mapping_p0 = nullptr);

// Only the P0 the mapping evaluation uses (kTypesAndMiss, all data, learned on the first
// train_scans scans), without the test tables.
StatusOr<LearnedP0> LearnMappingP0(std::span<const LabelledScan> scans, const BreakpointsOptions& options);

// A result table as JSON: rows = label before, columns = label after, r and counts.
nlohmann::json TableJson(const mapping::ResultTable& table);

}  // namespace mapserver::eval
