// Helpers of the server tests: synthetic scans with known dynamic types, the real
// kitti00-semantic-mini frames, and reading every cell of a map.
// Thread-safety: free functions.
#pragma once

#include <gtest/gtest.h>

#include <algorithm>
#include <string>
#include <tuple>
#include <vector>

#include "readers/labelled_scans.h"
#include "server/core/mapping/multi_class_map.h"
#include "server/map_runtime.h"
#include "tests/testdata/testdata.h"

namespace mapserver::testing {

// A sensor at `sensor_m` looking at a wall x = sensor.x + 6 m, y in [-3, 3], z in [-1, 2] (map
// frame), every `step_m`. Points with y < 0 are certainly `left`, the others certainly `right`.
struct SyntheticScan {
  std::vector<PointXYZI> points_sensor;
  std::vector<DynamicProbabilities> probabilities;
  Transform3d T_map_sensor = Transform3d::Identity();

  mapping::ScanInput Input() const { return {points_sensor, probabilities, T_map_sensor}; }
};

inline SyntheticScan WallScan(const Eigen::Vector3d& sensor_m, DynamicType left, DynamicType right,
                              double step_m = 0.05) {
  SyntheticScan scan;
  scan.T_map_sensor.translation() = sensor_m;
  for (double y = -3.0; y <= 3.0; y += step_m) {
    for (double z = -1.0; z <= 2.0; z += step_m) {
      scan.points_sensor.push_back({6.0f, static_cast<float>(y), static_cast<float>(z), 0.5f});
      scan.probabilities.push_back(DynamicProbabilities::Certain(y < 0 ? left : right));
    }
  }
  return scan;
}

// Integrates `scan` into the runtime's map `map_id` and reports it (no log record).
inline mapping::IntegrationStats IntegrateReported(MapRuntime& runtime, const std::string& map_id,
                                                  const mapping::ScanInput& input) {
  auto handle = runtime.FindMap(map_id);
  EXPECT_TRUE(handle.ok()) << handle.status().ToString();
  if (!handle.ok()) return {};
  const mapping::IntegrationStats stats = (*handle)->map().Integrate(input);
  runtime.OnIntegrated(map_id, stats.scan, 0);
  return stats;
}

// The first `count` real labelled frames of kitti00-semantic-mini, every 4th point, with their
// labels as certain probabilities.
inline std::vector<readers::LabelledScan> KittiFrames(size_t count) {
  auto scans = readers::LoadSemanticKitti(testdata::DataPath("kitti00-semantic-mini"));
  EXPECT_TRUE(scans.ok()) << scans.status().ToString();
  if (!scans.ok()) return {};
  std::vector<readers::LabelledScan> out;
  for (size_t i = 0; i < std::min(count, scans->size()); ++i) {
    readers::LabelledScan scan = std::move((*scans)[i]);
    readers::LabelledScan thin;
    thin.T_map_sensor = scan.T_map_sensor;
    for (size_t p = 0; p < scan.points_sensor.size(); p += 4) {
      thin.points_sensor.push_back(scan.points_sensor[p]);
      thin.probabilities.push_back(scan.labelled[p] ? DynamicProbabilities::Certain(scan.truth[p])
                                                    : DynamicProbabilities{});
    }
    out.push_back(std::move(thin));
  }
  return out;
}

inline mapping::ScanInput InputOf(const readers::LabelledScan& scan) {
  return {scan.points_sensor, scan.probabilities, scan.T_map_sensor};
}

// Every known cell of `map` (reflectance filter off), in (z, y, x) order.
// The order of region answers (map.proto GetRegionResponse.cells): blocks in (z, y, x) order of
// their keys, cells (or merged cells, `group` = cell >> lod) in (z, y, x) order inside a block.
inline std::tuple<int32_t, int32_t, int32_t, int32_t, int32_t, int32_t> RegionOrderKey(const mapping::CellIndex& group,
                                                                                     uint32_t lod) {
  const int unit_shift = lod >= static_cast<uint32_t>(mapping::kBlockShift) ? 0 : mapping::kBlockShift - static_cast<int>(lod);
  return {group.z >> unit_shift, group.y >> unit_shift, group.x >> unit_shift, group.z, group.y, group.x};
}

inline std::vector<mapping::CellReading> AllCells(const mapping::MultiClassMap& map) {
  mapping::RegionFilter everything;
  everything.min_reflectance = 0.f;
  const double big = 1e5;
  std::vector<mapping::CellReading> cells = map.ReadRegion(
      Eigen::AlignedBox3d(Eigen::Vector3d::Constant(-big), Eigen::Vector3d::Constant(big)),
      everything);
  std::sort(cells.begin(), cells.end(),
            [](const auto& a, const auto& b) { return RegionOrderKey(a.cell, 0) < RegionOrderKey(b.cell, 0); });
  return cells;
}

}  // namespace mapserver::testing
