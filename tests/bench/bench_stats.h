// Latency figures shared by the mapbench benchmarks.
#pragma once

#include <algorithm>
#include <cmath>
#include <nlohmann/json.hpp>
#include <vector>

namespace mapserver::bench {

// The q-quantile of `values` (linear between the two nearest ranks); NaN for none.
inline double Percentile(std::vector<double> values, double q) {
  if (values.empty()) return std::nan("");
  std::sort(values.begin(), values.end());
  const double rank = q * static_cast<double>(values.size() - 1);
  const auto lo = static_cast<size_t>(std::floor(rank));
  const auto hi = static_cast<size_t>(std::ceil(rank));
  return values[lo] + (values[hi] - values[lo]) * (rank - static_cast<double>(lo));
}

// {"p50", "p99", "count"} of latencies in ms.
inline nlohmann::json LatencySummary(const std::vector<double>& ms) {
  return {{"p50", Percentile(ms, 0.5)}, {"p99", Percentile(ms, 0.99)}, {"count", ms.size()}};
}

}  // namespace mapserver::bench
