#include "server/core/registration/voxel_point_map.h"

#include <algorithm>
#include <cmath>
#include <unordered_set>
#include <utility>

namespace mapserver::registration {
namespace {

VoxelIndex IndexAt(const Eigen::Vector3d& p, double voxel_size_m) {
  return {static_cast<int32_t>(std::floor(p.x() / voxel_size_m)), static_cast<int32_t>(std::floor(p.y() / voxel_size_m)),
          static_cast<int32_t>(std::floor(p.z() / voxel_size_m))};
}

}  // namespace

std::vector<Eigen::Vector3d> VoxelDownsample(const std::vector<Eigen::Vector3d>& points, double voxel_size_m) {
  std::unordered_set<VoxelIndex, VoxelIndexHash> seen;
  seen.reserve(points.size());
  std::vector<Eigen::Vector3d> out;
  for (const Eigen::Vector3d& p : points) {
    if (seen.insert(IndexAt(p, voxel_size_m)).second) out.push_back(p);
  }
  return out;
}

VoxelPointMap::VoxelPointMap(double voxel_size_m, int max_points_per_voxel)
    : voxel_size_m_(voxel_size_m),
      max_points_per_voxel_(std::max(1, max_points_per_voxel)),
      min_spacing_sq_(voxel_size_m * voxel_size_m / static_cast<double>(std::max(1, max_points_per_voxel))) {}

VoxelIndex VoxelPointMap::IndexOf(const Eigen::Vector3d& p) const { return IndexAt(p, voxel_size_m_); }

void VoxelPointMap::Add(const std::vector<Eigen::Vector3d>& points) {
  for (const Eigen::Vector3d& p : points) {
    std::vector<Eigen::Vector3d>& voxel = voxels_[IndexOf(p)];
    if (voxel.size() >= static_cast<size_t>(max_points_per_voxel_)) continue;
    const bool crowded = std::any_of(voxel.begin(), voxel.end(), [&](const Eigen::Vector3d& q) {
      return (q - p).squaredNorm() < min_spacing_sq_;
    });
    if (crowded) continue;
    if (voxel.empty()) voxel.reserve(static_cast<size_t>(max_points_per_voxel_));
    voxel.push_back(p);
    ++num_points_;
  }
}

void VoxelPointMap::RemoveFartherThan(const Eigen::Vector3d& center, double distance_m) {
  const double max_sq = distance_m * distance_m;
  for (auto it = voxels_.begin(); it != voxels_.end();) {
    if (!it->second.empty() && (it->second.front() - center).squaredNorm() > max_sq) {
      num_points_ -= it->second.size();
      it = voxels_.erase(it);
    } else {
      ++it;
    }
  }
}

void VoxelPointMap::Clear() {
  voxels_.clear();
  num_points_ = 0;
}

int VoxelPointMap::Nearest(const Eigen::Vector3d& query, double max_distance_m, int k,
                           std::vector<Eigen::Vector3d>* out) const {
  // The k best (squared distance, point), kept sorted; k is small (a handful).
  std::pair<double, Eigen::Vector3d> best[16];
  const int want = std::clamp(k, 1, 16);
  int found = 0;
  double worst_sq = max_distance_m * max_distance_m;
  const VoxelIndex c = IndexOf(query);
  for (int dx = -1; dx <= 1; ++dx) {
    for (int dy = -1; dy <= 1; ++dy) {
      for (int dz = -1; dz <= 1; ++dz) {
        const auto it = voxels_.find({c.x + dx, c.y + dy, c.z + dz});
        if (it == voxels_.end()) continue;
        for (const Eigen::Vector3d& p : it->second) {
          const double d_sq = (p - query).squaredNorm();
          if (d_sq > worst_sq) continue;
          int at = std::min(found, want - 1);
          if (found < want) ++found;
          while (at > 0 && best[at - 1].first > d_sq) {
            best[at] = best[at - 1];
            --at;
          }
          best[at] = {d_sq, p};
          if (found == want) worst_sq = best[want - 1].first;
        }
      }
    }
  }
  out->resize(static_cast<size_t>(found));
  for (int i = 0; i < found; ++i) (*out)[static_cast<size_t>(i)] = best[i].second;
  return found;
}

}  // namespace mapserver::registration
