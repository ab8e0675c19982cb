#include "server/core/mapping/map_config.h"

#include <cmath>
#include <string>

namespace mapserver::mapping {

const char* RayTracingName(RayTracing tracing) {
  return tracing == RayTracing::kEndCell ? "end_cell" : "every_ray";
}

std::vector<std::string> RayTracingNames() {
  return {RayTracingName(RayTracing::kEveryRay), RayTracingName(RayTracing::kEndCell)};
}

StatusOr<RayTracing> ParseRayTracing(std::string_view name) {
  if (name == "every_ray") return RayTracing::kEveryRay;
  if (name == "end_cell") return RayTracing::kEndCell;
  return InvalidArgumentError("ray_tracing: expected \"every_ray\" or \"end_cell\", got \"" +
                              std::string(name) + "\"");
}

Status MapConfig::Validate() const {
  if (!(std::isfinite(voxel_size_m) && voxel_size_m >= 0.01 && voxel_size_m <= 10.0)) {
    return InvalidArgumentError("voxel_size_m: expected a value in [0.01, 10], got " +
                                std::to_string(voxel_size_m));
  }
  if (!(std::isfinite(max_range_m) && max_range_m > 0.0 && max_range_m <= 1000.0)) {
    return InvalidArgumentError("max_range_m: expected a value in (0, 1000], got " +
                                std::to_string(max_range_m));
  }
  if (!(std::isfinite(min_range_m) && min_range_m >= 0.0 && min_range_m < max_range_m)) {
    return InvalidArgumentError("min_range_m: expected a value in [0, max_range_m), got " +
                                std::to_string(min_range_m));
  }
  if (!(measurement.eps_hit > 0.f && measurement.eps_hit < 1.f)) {
    return InvalidArgumentError("eps_hit: expected a value in (0, 1)");
  }
  if (!(measurement.eps_miss > 0.f && measurement.eps_miss < 1.f)) {
    return InvalidArgumentError("eps_miss: expected a value in (0, 1)");
  }
  if (!(breaks.p0 >= 0.f && breaks.p0 <= 1.f)) {
    return InvalidArgumentError("p0: expected a value in [0, 1], got " + std::to_string(breaks.p0));
  }
  if (break_window < 2 || break_window > 255) {
    return InvalidArgumentError("break_window: expected a value in [2, 255], got " +
                                std::to_string(break_window));
  }
  return Status::Ok();
}

}  // namespace mapserver::mapping
