// Baseline maps of thesis ch. 7.4.5 that the break point methods are compared against.
//
//  - "All data": a MultiClassMap whose config has BreakMethod::kNone (no class here).
//  - "Last scan" / "last three scans": LastScansMap with k = 1 / k = 3. It keeps copies of the
//    last k scans and rebuilds an all-data map of exactly those scans after every Integrate.
//
// Thread-safety: LastScansMap is not thread-safe (one writer; map() must not be read while
// Integrate runs).
#pragma once

#include <cstddef>
#include <deque>
#include <memory>
#include <vector>

#include "common/dynamic_probabilities.h"
#include "server/core/mapping/map_config.h"
#include "server/core/mapping/multi_class_map.h"
#include "common/pose.h"
#include "common/scan.h"
#include "common/status.h"

namespace mapserver::mapping {

class LastScansMap {
 public:
  // `config` is used as given except that breaks.method is kNone (the baseline keeps all data of
  // its k scans; mode, voxel size, ranges, measurement model and reflectance method are kept).
  // Errors: INVALID_ARGUMENT when k == 0 or the config does not validate.
  static StatusOr<std::unique_ptr<LastScansMap>> Create(const MapConfig& config, size_t k);

  // Copies the scan (points, probabilities, pose), drops the oldest copy beyond k and rebuilds
  // map() from the kept scans, oldest first. Returns the stats of integrating `input` into the
  // rebuilt map. Costs k integrations.
  IntegrationStats Integrate(const ScanInput& input, int threads = 1);

  // The all-data map of the last min(k, scans seen) scans (empty before the first Integrate).
  // Its scan indices run 1..k, not the global scan count. Valid until the next Integrate.
  const MultiClassMap& map() const { return *map_; }
  size_t k() const { return k_; }
  size_t scans_kept() const { return kept_.size(); }
  // The effective config (breaks.method == kNone).
  const MapConfig& config() const { return config_; }

 private:
  struct StoredScan {
    std::vector<PointXYZI> points_sensor;
    std::vector<DynamicProbabilities> probabilities;
    Transform3d T_map_sensor = Transform3d::Identity();
  };

  LastScansMap(const MapConfig& config, size_t k, std::unique_ptr<MultiClassMap> map)
      : config_(config), k_(k), map_(std::move(map)) {}

  MapConfig config_;
  size_t k_;
  std::deque<StoredScan> kept_;
  std::unique_ptr<MultiClassMap> map_;
};

}  // namespace mapserver::mapping
