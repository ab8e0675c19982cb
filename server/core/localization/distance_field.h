// Distance from every cell of a raster around the map to the closest road (thesis ch. 3.3.4: the
// "pre-computed distance transform maps" of the sensor model). The roads of the chosen layers are
// rasterised at the field's resolution and an exact Euclidean distance transform (OpenCV, inside
// the .cc only) gives per cell the distance from its centre to the closest road cell.
// Accuracy: roads are drawn as lines of cells, so a distance differs from the exact distance to
// the polyline by up to about 0.8 · resolution (measured against brute force in the tests).
// Layout: row-major float raster, row iy, column ix; cell (ix, iy) covers
// [origin + ix·res, origin + (ix+1)·res) × [origin_y + iy·res, …) in the map frame. The raw raster
// is exposed so that hot loops (the particle filter) can index it directly.
// Thread-safety: immutable after Build/Load; share it read-only (e.g. std::shared_ptr<const>).
#pragma once

#include <Eigen/Geometry>
#include <cmath>
#include <cstdint>
#include <string>
#include <optional>
#include <vector>

#include "server/core/planning/road_graph.h"
#include "common/status.h"

namespace mapserver::localization {

struct DistanceFieldOptions {
  double resolution_m = 0.5;
  // Region of the raster in the map frame; empty: the bounds of the road shapes.
  Eigen::AlignedBox2d bounds_map;
  double margin_m = 50.0;  // added around the region on every side
  uint8_t layers = planning::kVehicleLayer;  // roads of these layers (a mask) count
  // Refuse rasters larger than this many cells (memory guard: 4 bytes per cell).
  int64_t max_cells = 200'000'000;
};

class DistanceField {
 public:
  DistanceField() = default;

  // Errors: INVALID_ARGUMENT (resolution <= 0 or not finite, an empty region and no roads of the
  // layers), RESOURCE_EXHAUSTED (the raster would exceed max_cells).
  static StatusOr<DistanceField> Build(const planning::RoadGraph& graph, const DistanceFieldOptions& options);
  // Same from plain polylines in the map frame (each with at least one point).
  static StatusOr<DistanceField> BuildFromPolylines(const std::vector<std::vector<Eigen::Vector2d>>& roads_map,
                                                    const DistanceFieldOptions& options);

  // Binary file (magic, header, raster). Errors: UNAVAILABLE/NOT_FOUND for I/O, DATA_LOSS for a
  // truncated or foreign file.
  Status Save(const std::string& path) const;
  static StatusOr<DistanceField> Load(const std::string& path);

  int width() const { return width_; }
  int height() const { return height_; }
  double resolution_m() const { return resolution_m_; }
  const Eigen::Vector2d& origin_map() const { return origin_map_; }  // corner of cell (0, 0)
  uint8_t layers() const { return layers_; }
  const float* data() const { return dist_m_.data(); }  // width·height distances [m]
  // Distance returned for points outside the raster [m]: the largest distance in it.
  float outside_distance_m() const { return outside_m_; }
  bool empty() const { return dist_m_.empty(); }
  // The raster's area in the map frame: the roads' bounds and the margin.
  Eigen::AlignedBox2d ExtentMap() const {
    return {origin_map_, origin_map_ + resolution_m_ * Eigen::Vector2d(width_, height_)};
  }

  bool Contains(const Eigen::Vector2d& p_map) const {
    const double fx = (p_map.x() - origin_map_.x()) / resolution_m_;
    const double fy = (p_map.y() - origin_map_.y()) / resolution_m_;
    return fx >= 0.0 && fy >= 0.0 && fx < width_ && fy < height_;
  }
  // Distance of the cell that holds p_map [m]; outside_distance_m() outside the raster.
  float NearestM(const Eigen::Vector2d& p_map) const {
    const double fx = (p_map.x() - origin_map_.x()) / resolution_m_;
    const double fy = (p_map.y() - origin_map_.y()) / resolution_m_;
    if (!(fx >= 0.0 && fy >= 0.0 && fx < width_ && fy < height_)) return outside_m_;
    return dist_m_[static_cast<size_t>(static_cast<int>(fy)) * static_cast<size_t>(width_) +
                   static_cast<size_t>(static_cast<int>(fx))];
  }
  // Bilinear interpolation between the four closest cell centres [m] (clamped at the border);
  // outside_distance_m() outside the raster.
  float BilinearM(const Eigen::Vector2d& p_map) const;
  // Direction of the road segment closest to the cell that holds p_map, in [0, π) [rad] (a road
  // runs both ways); nullopt outside the raster or where no road is in it.
  std::optional<double> RoadHeadingRad(const Eigen::Vector2d& p_map) const;

 private:
  int width_ = 0;
  int height_ = 0;
  double resolution_m_ = 0.5;
  Eigen::Vector2d origin_map_ = Eigen::Vector2d::Zero();
  uint8_t layers_ = 0;
  float outside_m_ = 0.f;
  std::vector<float> dist_m_;
  // Per cell, the closest road's direction: 1 + round(heading / π · 254) with heading in [0, π);
  // 0: none.
  std::vector<uint8_t> heading_code_;
};

// Exact distance from p to the closest of the polylines [m] (a brute-force reference).
double DistanceToPolylinesM(const Eigen::Vector2d& p, const std::vector<std::vector<Eigen::Vector2d>>& roads);

// The edge shapes of the graph whose layers intersect `layers`.
std::vector<std::vector<Eigen::Vector2d>> RoadPolylines(const planning::RoadGraph& graph, uint8_t layers);

}  // namespace mapserver::localization
