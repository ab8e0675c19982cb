// The static part of a MultiClassMap as registration sees it (issue 20): the centres of the cells
// whose most likely type is static, with hit evidence since their last break point and a
// reflectance of at least min_reflectance (0 by default: a reflectance filter keeps the lower
// cells of the ground, where fewer rays pass, and registration then puts the sensor 0.09-0.11 m
// low on kitti-tracking-0000 with 0.2 and 0.5; `mapeval localize`), read through the map's region reads (no copy of the
// map; blocks not resident come from the stored map as for a region query).
// Thread-safety: as MultiClassMap's reads (concurrent with commits).
#pragma once

#include "server/core/mapping/multi_class_map.h"
#include "server/core/registration/map_localizer.h"

namespace mapserver::pipeline {

class MapStaticView : public registration::StaticMapView {
 public:
  // `map` outlives the view.
  explicit MapStaticView(const mapping::MultiClassMap& map, float min_reflectance = 0.0f)
      : map_(map), min_reflectance_(min_reflectance) {}
  std::vector<Eigen::Vector3d> StaticPoints(const Eigen::AlignedBox3d& box_map) const override;
  // The box of the map's allocated blocks.
  std::optional<Eigen::AlignedBox3d> Bounds() const override;
  uint64_t version() const override { return map_.version(); }

 private:
  const mapping::MultiClassMap& map_;
  float min_reflectance_;
};

}  // namespace mapserver::pipeline
