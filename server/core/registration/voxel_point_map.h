// Points in a voxel hash (the target of scan registration): each voxel of `voxel_size_m` keeps at
// most `max_points_per_voxel` points, each at least voxel_size_m / sqrt(max_points_per_voxel)
// from the others (the first ones added that are), so the map's density is bounded however
// often a place is seen and the kept points spread over the voxel. Nearest-neighbour queries search the 27 voxels around a point,
// so they find neighbours up to at least one voxel away (farther ones only where the voxels
// around reach). Frames: the map's points are in one frame chosen by the caller (`odom` for
// LiDAR odometry, `map` for scan-to-map registration).
// Thread-safety: const queries may run concurrently; Add/Remove need exclusive access.
#pragma once

#include <Eigen/Core>

#include <cstddef>
#include <cstdint>
#include <unordered_map>
#include <vector>

namespace mapserver::registration {

struct VoxelIndex {
  int32_t x = 0, y = 0, z = 0;
  bool operator==(const VoxelIndex&) const = default;
};

struct VoxelIndexHash {
  size_t operator()(const VoxelIndex& v) const {
    // Three large primes (the usual spatial hash).
    return static_cast<size_t>(static_cast<uint64_t>(static_cast<uint32_t>(v.x)) * 73856093u ^
                               static_cast<uint64_t>(static_cast<uint32_t>(v.y)) * 19349669u ^
                               static_cast<uint64_t>(static_cast<uint32_t>(v.z)) * 83492791u);
  }
};

// The first point of each voxel of `voxel_size_m`, in input order.
std::vector<Eigen::Vector3d> VoxelDownsample(const std::vector<Eigen::Vector3d>& points, double voxel_size_m);

class VoxelPointMap {
 public:
  // `voxel_size_m` > 0, `max_points_per_voxel` >= 1.
  VoxelPointMap(double voxel_size_m, int max_points_per_voxel);

  double voxel_size_m() const { return voxel_size_m_; }
  size_t num_points() const { return num_points_; }
  size_t num_voxels() const { return voxels_.size(); }
  bool empty() const { return num_points_ == 0; }

  void Add(const std::vector<Eigen::Vector3d>& points);
  // Drops the voxels whose first point lies farther than `distance_m` from `center`.
  void RemoveFartherThan(const Eigen::Vector3d& center, double distance_m);
  void Clear();

  // Up to `k` nearest points within `max_distance_m` of `query`, nearest first, into `out`
  // (resized); the number found.
  int Nearest(const Eigen::Vector3d& query, double max_distance_m, int k, std::vector<Eigen::Vector3d>* out) const;

  VoxelIndex IndexOf(const Eigen::Vector3d& p) const;

 private:
  double voxel_size_m_;
  int max_points_per_voxel_;
  double min_spacing_sq_;
  size_t num_points_ = 0;
  std::unordered_map<VoxelIndex, std::vector<Eigen::Vector3d>, VoxelIndexHash> voxels_;
};

}  // namespace mapserver::registration
