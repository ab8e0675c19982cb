#include "server/core/mapping/baselines.h"

#include <string>
#include <utility>

namespace mapserver::mapping {

StatusOr<std::unique_ptr<LastScansMap>> LastScansMap::Create(const MapConfig& config, size_t k) {
  if (k == 0) return InvalidArgumentError("last scans map: k must be at least 1");
  MapConfig all_data = config;
  all_data.breaks.method = BreakMethod::kNone;
  StatusOr<std::unique_ptr<MultiClassMap>> map = MultiClassMap::Create(all_data);
  if (!map.ok()) return map.status();
  return std::unique_ptr<LastScansMap>(new LastScansMap(all_data, k, std::move(*map)));
}

IntegrationStats LastScansMap::Integrate(const ScanInput& input, int threads) {
  StoredScan copy;
  copy.points_sensor.assign(input.points_sensor.begin(), input.points_sensor.end());
  copy.probabilities.assign(input.probabilities.begin(), input.probabilities.end());
  copy.T_map_sensor = input.T_map_sensor;
  kept_.push_back(std::move(copy));
  while (kept_.size() > k_) kept_.pop_front();

  // The config validated in Create, so a fresh map cannot fail.
  map_ = std::move(*MultiClassMap::Create(config_));
  IntegrationStats last;
  for (const StoredScan& s : kept_) {
    ScanInput in;
    in.points_sensor = s.points_sensor;
    in.probabilities = s.probabilities;
    in.T_map_sensor = s.T_map_sensor;
    last = map_->Integrate(in, threads);
  }
  return last;
}

}  // namespace mapserver::mapping
