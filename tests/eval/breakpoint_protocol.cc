#include "tests/eval/breakpoint_protocol.h"

#include <atomic>
#include <chrono>
#include <cmath>
#include <thread>

#include "tests/eval/eval_random.h"

namespace mapserver::eval {
namespace {

using mapping::BreakMethod;
using mapping::Histogram4;
using nlohmann::json;

const char* kLabelNames[] = {"static", "movable", "moving"};

Histogram4 ProtocolHistogram(const DynamicProbabilities& p, PoolMode mode,
                             const mapping::MeasurementModel& measurement) {
  if (mode == PoolMode::kTypes) return {p.p_static, p.p_movable, p.p_moving, 0.f};
  // One hit merged exactly as the map merges it (eq. 7.2 with one measurement).
  mapping::ScanAccumulator acc;
  mapping::AccumulateHit(acc, p);
  return mapping::MergeScan(acc, measurement);
}

json CountsJson(const std::array<size_t, mapping::kNumLabels>& n) {
  json j;
  for (int l = 0; l < mapping::kNumLabels; ++l) j[kLabelNames[l]] = n[static_cast<size_t>(l)];
  return j;
}

double SecondsSince(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

struct Variant {
  SampledPools train;
  SampledPools test;
  mapping::ProtocolStream train_stream;
  mapping::ProtocolStream test_stream;
};

StatusOr<Variant> MakeVariant(std::span<const LabelledScan> scans, const BreakpointsOptions& o,
                              PoolMode mode, bool filtered) {
  if (o.train_scans == 0 || o.train_scans >= scans.size()) {
    return InvalidArgumentError("breakpoints: train_scans must leave at least one scan to train and one to test (" +
                                std::to_string(o.train_scans) + " of " + std::to_string(scans.size()) + ")");
  }
  const uint64_t variant_seed = MixSeed(o.seed, static_cast<uint64_t>(mode) * 2 + (filtered ? 1 : 0));
  PoolOptions po;
  po.filtered = filtered;
  po.mode = mode;
  po.measurement = o.measurement;
  Variant v;
  po.per_type = o.train_per_type;
  po.seed = MixSeed(variant_seed, 1);
  v.train = SamplePools(scans.subspan(0, o.train_scans), po);
  po.per_type = o.test_per_type;
  po.seed = MixSeed(variant_seed, 2);
  v.test = SamplePools(scans.subspan(o.train_scans), po);
  for (int l = 0; l < mapping::kNumLabels; ++l) {
    if (v.train.used[static_cast<size_t>(l)] == 0 || v.test.used[static_cast<size_t>(l)] == 0) {
      return InvalidArgumentError(std::string("breakpoints: no labelled ") + kLabelNames[l] +
                                  " measurement in the training or test scans");
    }
  }
  mapping::StreamOptions so;
  so.num_measurements = o.train_stream_length;
  if (so.num_measurements == 0) {
    for (size_t n : v.train.used) so.num_measurements += n;
  }
  so.seed = MixSeed(variant_seed, 3);
  StatusOr<mapping::ProtocolStream> train = mapping::MakeProtocolStream(v.train.pools, so);
  if (!train.ok()) return train.status();
  so.num_measurements = o.test_stream_length;
  so.seed = MixSeed(variant_seed, 4);
  StatusOr<mapping::ProtocolStream> test = mapping::MakeProtocolStream(v.test.pools, so);
  if (!test.ok()) return test.status();
  v.train_stream = std::move(*train);
  v.test_stream = std::move(*test);
  return v;
}

LearnedP0 Learn(const mapping::ProtocolStream& stream, const BreakpointsOptions& o, uint64_t seed,
                json* details) {
  const auto t0 = std::chrono::steady_clock::now();
  mapping::ProbabilisticScorer scorer(stream, o.protocol);
  const mapping::P0SearchResult r = mapping::LearnP0([&](double p0) { return scorer(p0); }, seed,
                                                     o.restarts, o.stable_iterations);
  if (details != nullptr) {
    json linear = {{"p0", json::array()}, {"score", json::array()}};
    for (int i = 0; i <= o.linear_scan_steps && o.linear_scan_steps > 0; ++i) {
      const double p0 = static_cast<double>(i) / o.linear_scan_steps;
      linear["p0"].push_back(p0);
      linear["score"].push_back(scorer(p0));
    }
    *details = {{"p0", r.p0},
                {"train_score", r.score},
                {"restarts", o.restarts},
                {"stable_iterations", o.stable_iterations},
                {"search_iterations", r.trace.size()},
                {"detector_runs", scorer.num_runs()},
                {"seconds", SecondsSince(t0)}};
    if (o.linear_scan_steps > 0) (*details)["linear_scan_on_train"] = linear;
  }
  return {r.p0, r.score};
}

json Evaluate(const mapping::ProtocolStream& test, const BreakpointsOptions& o, double p0) {
  json out;
  const auto run = [&](BreakMethod method, double p) {
    mapping::ProtocolParams params = o.protocol;
    params.detector.method = method;
    params.detector.p0 = static_cast<float>(p);
    const mapping::ResultTable t = mapping::RunProtocol(test, params);
    return json{{"table", TableJson(t)}, {"score", mapping::Score(t)}};
  };
  out["entropy_mean_of_entropies"] = run(BreakMethod::kEntropyMeanOfEntropies, 0.0);
  out["entropy_mean_of_entropies"]["reading"] = "eq. 7.6 as printed: mean of the single-measurement entropies after b";
  out["entropy_of_mean"] = run(BreakMethod::kEntropyOfMean, 0.0);
  out["entropy_of_mean"]["reading"] = "the text's reading: entropy of the mean histogram after b (the map's entropy default)";
  out["probabilistic"] = run(BreakMethod::kProbabilistic, p0);
  out["probabilistic"]["p0"] = static_cast<double>(static_cast<float>(p0));
  return out;
}

}  // namespace

const char* PoolModeName(PoolMode mode) {
  return mode == PoolMode::kTypes ? "types" : "types+miss";
}

SampledPools SamplePools(std::span<const LabelledScan> scans, const PoolOptions& options) {
  std::array<std::vector<Histogram4>, mapping::kNumLabels> candidates;
  for (const LabelledScan& s : scans) {
    for (size_t i = 0; i < s.truth.size() && i < s.probabilities.size(); ++i) {
      if (!s.labelled[i]) continue;
      const DynamicProbabilities& p = s.probabilities[i];
      if (options.filtered && p.MostLikely() != s.truth[i]) continue;
      candidates[static_cast<size_t>(s.truth[i])].push_back(
          ProtocolHistogram(p, options.mode, options.measurement));
    }
  }
  SampledPools out;
  EvalRng rng(options.seed);
  for (size_t l = 0; l < candidates.size(); ++l) {
    out.available[l] = candidates[l].size();
    rng.SampleFront(candidates[l], options.per_type);
    out.used[l] = std::min(options.per_type, candidates[l].size());
    out.pools[l].assign(candidates[l].begin(), candidates[l].begin() + static_cast<long>(out.used[l]));
  }
  return out;
}

json TableJson(const mapping::ResultTable& table) {
  json r = json::array(), count = json::array();
  for (size_t a = 0; a < static_cast<size_t>(mapping::kNumLabels); ++a) {
    json row = json::array(), crow = json::array();
    for (size_t b = 0; b < static_cast<size_t>(mapping::kNumLabels); ++b) {
      const double v = table.r[a][b];
      row.push_back(std::isnan(v) ? json(nullptr) : json(std::round(v * 1000.0) / 1000.0));
      crow.push_back(table.count[a][b]);
    }
    r.push_back(row);
    count.push_back(crow);
  }
  return {{"rows", "label before"},
          {"columns", "label after"},
          {"labels", {"static", "movable", "moving"}},
          {"diagonal", "ratio of false breaks (positions without a change)"},
          {"off_diagonal", "ratio of detected changes"},
          {"r", r},
          {"count", count}};
}

StatusOr<json> RunBreakpoints(std::span<const LabelledScan> scans, const BreakpointsOptions& o,
                              LearnedP0* mapping_p0) {
  struct Task {
    PoolMode mode = PoolMode::kTypes;
    bool filtered = false;
    Status status = Status::Ok();
    json out;
    LearnedP0 p0;
  };
  std::vector<Task> tasks;
  for (PoolMode mode : o.modes) {
    for (bool filtered : {false, true}) {
      Task task;
      task.mode = mode;
      task.filtered = filtered;
      tasks.push_back(std::move(task));
    }
  }
  const auto run = [&](Task& task) {
    const auto t0 = std::chrono::steady_clock::now();
    StatusOr<Variant> v = MakeVariant(scans, o, task.mode, task.filtered);
    if (!v.ok()) {
      task.status = v.status();
      return;
    }
    json learn_details;
    const uint64_t learn_seed =
        MixSeed(o.seed, 100 + static_cast<uint64_t>(task.mode) * 2 + (task.filtered ? 1 : 0));
    task.p0 = Learn(v->train_stream, o, learn_seed, &learn_details);
    task.out = {
        {"train_pools", {{"available", CountsJson(v->train.available)}, {"used", CountsJson(v->train.used)}}},
        {"test_pools", {{"available", CountsJson(v->test.available)}, {"used", CountsJson(v->test.used)}}},
        {"train_stream", {{"measurements", v->train_stream.measurements.size()},
                          {"changes", v->train_stream.changes.size()}}},
        {"test_stream", {{"measurements", v->test_stream.measurements.size()},
                         {"changes", v->test_stream.changes.size()}}},
        {"learned_p0", learn_details},
        {"test", Evaluate(v->test_stream, o, task.p0.p0)}};
    task.out["seconds"] = SecondsSince(t0);
  };
  // The variants are independent: run them on up to o.threads threads.
  std::atomic<size_t> next{0};
  const auto work = [&] {
    for (size_t i = next++; i < tasks.size(); i = next++) run(tasks[i]);
  };
  std::vector<std::thread> pool;
  for (int t = 1; t < o.threads && static_cast<size_t>(t) < tasks.size(); ++t) pool.emplace_back(work);
  work();
  for (std::thread& t : pool) t.join();

  json out = json::object();
  json learned = json::object();
  bool have_mapping_p0 = false;
  for (const Task& task : tasks) {
    if (!task.status.ok()) return task.status;
    const char* data = task.filtered ? "filtered" : "all_data";
    out["modes"][PoolModeName(task.mode)][data] = task.out;
    learned[std::string(PoolModeName(task.mode)) + "/" + data] = {{"p0", task.p0.p0},
                                                                  {"train_score", task.p0.train_score}};
    // The mapping P0: types+miss, all data; types, all data when that mode was not run.
    const bool is_mapping = !task.filtered && (task.mode == PoolMode::kTypesAndMiss || !have_mapping_p0);
    if (is_mapping && mapping_p0 != nullptr) {
      *mapping_p0 = task.p0;
      have_mapping_p0 = task.mode == PoolMode::kTypesAndMiss;
    }
  }
  out["learned_p0"] = learned;
  return out;
}

StatusOr<LearnedP0> LearnMappingP0(std::span<const LabelledScan> scans, const BreakpointsOptions& o) {
  StatusOr<Variant> v = MakeVariant(scans, o, PoolMode::kTypesAndMiss, false);
  if (!v.ok()) return v.status();
  const uint64_t learn_seed = MixSeed(o.seed, 100 + static_cast<uint64_t>(PoolMode::kTypesAndMiss) * 2);
  return Learn(v->train_stream, o, learn_seed, nullptr);
}

}  // namespace mapserver::eval
