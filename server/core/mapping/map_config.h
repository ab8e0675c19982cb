// Configuration of one multi-class map (thesis ch. 6 and 7). Typed, with in-place defaults,
// validated once by Validate().
#pragma once

#include <cstdint>

#include "server/core/mapping/break_points.h"
#include "server/core/status.h"

namespace mapserver::mapping {

// How the reflectance probability of a cell is estimated (ch. 7.3.3.3).
enum class ReflectanceMethod : uint8_t {
  kReflection,        // eq. 7.11: H / (H + M)
  kDecayRate,         // eq. 7.12-7.13 (see EstimateCell for the units)
  kHistogram,         // eq. 7.14: 1 - p(miss) of the merged histograms since the last break
  kStaticReflection,  // ch. 6.3: alpha = sum(1 - p_dyn), beta = misses + sum(p_dyn)
};

// kMultiClass: ch. 7, dynamic measurements are hits of their type, break points reset cells.
// kStaticOnly: ch. 6, dynamic measurements count as misses, all data is kept (no breaks).
enum class MapMode : uint8_t { kMultiClass, kStaticOnly };

struct MapConfig {
  double voxel_size_m = 0.2;
  double max_range_m = 80.0;
  // Returns closer than this to the sensor are ignored (self-hits, degenerate points).
  double min_range_m = 0.5;
  MapMode mode = MapMode::kMultiClass;
  MeasurementModel measurement;  // eps_hit, eps_miss, merge method (eq. 7.2-7.4)
  BreakParams breaks{BreakMethod::kProbabilistic, 0.5f};
  // Merged per-scan histograms a cell keeps explicitly; older ones live in running sums.
  uint32_t break_window = static_cast<uint32_t>(kDefaultBreakWindow);
  ReflectanceMethod reflectance = ReflectanceMethod::kHistogram;

  // Effective break parameters (static-only mode never breaks).
  BreakParams EffectiveBreaks() const {
    return mode == MapMode::kStaticOnly ? BreakParams{BreakMethod::kNone, breaks.p0} : breaks;
  }
  Status Validate() const;
};

}  // namespace mapserver::mapping
