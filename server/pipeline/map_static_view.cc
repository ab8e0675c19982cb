#include "server/pipeline/map_static_view.h"

#include <limits>

namespace mapserver::pipeline {

std::vector<Eigen::Vector3d> MapStaticView::StaticPoints(const Eigen::AlignedBox3d& box_map) const {
  mapping::RegionFilter filter;
  filter.min_reflectance = min_reflectance_;
  filter.type_mask = static_cast<uint8_t>(1u << static_cast<unsigned>(DynamicType::kStatic));
  filter.hits_only = true;
  const std::vector<mapping::CellReading> cells = map_.ReadRegion(box_map, filter);
  std::vector<Eigen::Vector3d> out;
  out.reserve(cells.size());
  for (const mapping::CellReading& c : cells) out.push_back(c.center_m.cast<double>());
  return out;
}

std::optional<Eigen::AlignedBox3d> MapStaticView::Bounds() const {
  constexpr int32_t kFar = std::numeric_limits<int32_t>::max() / 2;
  const std::vector<mapping::BlockCoord> blocks = map_.BlocksOverlapping({-kFar, -kFar, -kFar}, {kFar, kFar, kFar});
  if (blocks.empty()) return std::nullopt;
  Eigen::AlignedBox3d box;
  const double side_m = map_.config().voxel_size_m * mapping::kBlockSide;
  for (const mapping::BlockCoord& b : blocks) {
    const Eigen::Vector3d lo(b.x * side_m, b.y * side_m, b.z * side_m);
    box.extend(lo);
    box.extend(lo + Eigen::Vector3d::Constant(side_m));
  }
  return box;
}

}  // namespace mapserver::pipeline
