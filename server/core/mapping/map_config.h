// Configuration of one multi-class map (thesis ch. 6 and 7). Typed, with in-place defaults,
// validated once by Validate().
#pragma once

#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

#include "server/core/mapping/break_points.h"
#include "common/status.h"

namespace mapserver::mapping {

// How the reflectance probability of a cell is estimated (ch. 7.3.3.3).
enum class ReflectanceMethod : uint8_t {
  kReflection,        // eq. 7.11: H / (H + M)
  kDecayRate,         // eq. 7.12-7.13 (see EstimateCell for the units)
  kHistogram,         // eq. 7.14: 1 - p(miss) of the merged histograms since the last break
  kStaticReflection,  // ch. 6.3: alpha = sum(1 - p_dyn), beta = misses + sum(p_dyn)
};

// How the rays of one scan are traced (ch. 7.3.3.1).
// kEveryRay: each point's ray on its own, as the thesis.
// kEndCell: the rays of one scan that end in the same cell (hits there, or misses clipped at max
//   range there) are traced once, from the sensor to the mean of their end points, and every cell
//   on that path counts all of them as misses (and their summed length). Hits still enter the end
//   cell point by point with their own probabilities, so hits and the number of misses per scan
//   are kept; what changes is that the misses of rays whose paths part (by at most one cell's
//   width at the end) go to the representative's cells. A bundle of one ray is traced exactly.
//   A KITTI HDL-64 scan at 0.2 m: 124.7k rays become 31.8k bundles, 11.7 M cell steps 4.8 M
//   (`mapbench integrate --ray-tracing end_cell`).
enum class RayTracing : uint8_t { kEveryRay, kEndCell };
// "every_ray" / "end_cell" (config files, map records, tools).
const char* RayTracingName(RayTracing tracing);
// Every name, in enum order.
std::vector<std::string> RayTracingNames();
StatusOr<RayTracing> ParseRayTracing(std::string_view name);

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
  RayTracing ray_tracing = RayTracing::kEveryRay;

  // Effective break parameters (static-only mode never breaks).
  BreakParams EffectiveBreaks() const {
    return mode == MapMode::kStaticOnly ? BreakParams{BreakMethod::kNone, breaks.p0} : breaks;
  }
  Status Validate() const;
};

}  // namespace mapserver::mapping
