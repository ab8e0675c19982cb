// Spherical projection of a LiDAR scan into an H x W range image and the per-pixel modalities of
// thesis ch. 5.3.1: range (eq. 5.1), intensity (eq. 5.2), height and rangeDiff (eq. 5.3).
// Rows run from the top of the vertical field of view down, columns from azimuth +pi (behind,
// left side) clockwise seen from above, so the forward direction (+x) is the middle column.
// Thread-safety: pure functions on values.
#pragma once

#include <cstdint>
#include <span>
#include <string>
#include <vector>

#include "common/pose.h"
#include "common/scan.h"
#include "common/status.h"

namespace mapserver::dynamics {

// Where a point's row comes from: its elevation binned evenly over the field of view, or the
// laser ring the sensor reported (ScanFrame.rings), ring 0 being the top or the bottom beam
// (sensors differ: Ouster numbers from the top, Velodyne drivers from the bottom). Rings give the
// exact row of sensors whose beams are not evenly spaced.
inline constexpr char kRowsFromElevation[] = "elevation";
inline constexpr char kRowsFromRingTopFirst[] = "ring_top_first";
inline constexpr char kRowsFromRingBottomFirst[] = "ring_bottom_first";

struct RangeImageConfig {
  int height = 64;     // laser rows (HDL-64: 64; 32- and 16-beam sensors: 32, 16)
  int width = 2048;    // azimuth columns
  double fov_up_deg = 2.0;      // HDL-64E: +2.0 deg
  double fov_down_deg = -24.8;  // HDL-64E: -24.8 deg
  // kRowsFromElevation, kRowsFromRingTopFirst or kRowsFromRingBottomFirst. Frames without
  // rings always take their rows from the elevation.
  std::string rows = kRowsFromElevation;
  Status Validate() const;
};

// Pixel lookup of one configuration (precomputed angles); used by every projection.
class RangeImageProjector {
 public:
  explicit RangeImageProjector(const RangeImageConfig& config);
  // Pixel index (row * width + col) of a point in the sensor frame and its range [m], or -1 for a
  // non-finite point or one at the origin.
  int32_t Pixel(double x, double y, double z, double* range_m) const;
  // The same with the row from the point's laser ring when the configuration says so (-1 for a
  // ring beyond the image's rows).
  int32_t PixelOfRing(double x, double y, double z, uint16_t ring, double* range_m) const;
  bool rows_from_rings() const { return ring_rows_ != 0; }

 private:
  int Column(double x, double y) const;
  int height_, width_;
  double up_rad_, fov_rad_;
  int ring_rows_ = 0;  // 0: elevation, 1: ring 0 at the top, 2: ring 0 at the bottom
};

// Only the range of the closest point per pixel (0: empty) of `points` mapped by `T_image_points`
// (e.g. an older scan seen from the current sensor pose); `range_m` is resized to the pixel count.
void ProjectRangesOnly(std::span<const PointXYZI> points, const Eigen::Isometry3d& T_image_points,
                       const RangeImageConfig& config, std::vector<float>* range_m);

struct RangeImage {
  int height = 0;
  int width = 0;
  // Per pixel (row * width + col): the closest point falling into it, or -1 for an empty pixel.
  std::vector<int32_t> point_of_pixel;
  // Per point: its pixel, or -1 for a point that could not be projected (non-finite, at the origin).
  std::vector<int32_t> pixel_of_point;
  std::vector<uint16_t> points_in_pixel;
  // Modalities, per pixel; 0 in empty pixels.
  std::vector<float> range_m;     // eq. 5.1: minimum range of the pixel's points
  std::vector<float> intensity;   // eq. 5.2: mean intensity
  std::vector<float> height_m;    // mean z (sensor frame, up)
  std::vector<float> range_diff;  // eq. 5.3

  size_t pixels() const { return static_cast<size_t>(height) * static_cast<size_t>(width); }
  // Share of projected points that are the closest point of their own pixel.
  double ShareOfPointsOwningTheirPixel() const;
};

// Projects the points (sensor frame) into the image and computes all modalities. `rings` (one
// per point, or empty) give the rows when config.rows names a ring order.
StatusOr<RangeImage> ProjectToRangeImage(std::span<const PointXYZI> points_sensor,
                                         const RangeImageConfig& config, std::span<const uint16_t> rings = {});

// The HDL-64 rows each beam stands for in a scan of `beams` beams DERIVED from an HDL-64 one
// (64 / beams, the `keep_every` of PointsOfEveryNthRow with the default RangeImageConfig).
// INVALID_ARGUMENT "beams: ..." unless `beams` divides the HDL-64's 64 rings.
StatusOr<int> Hdl64RowsPerBeam(int beams);

// The indices of the points in every `keep_every`-th row of `image` (a point's row from its
// elevation), in order: what a sensor of 1/keep_every the beams over the same field of view would
// have seen (issue 19: 32- and 16-beam scans DERIVED from the HDL-64's). Points that do not
// project are left out. `keep_every` >= 1.
std::vector<size_t> PointsOfEveryNthRow(std::span<const PointXYZI> points_sensor, int keep_every,
                                        const RangeImageConfig& image);

// The image of a sensor with fewer beams shown to a model trained on `factor` times as many rows
// over the same field of view and columns (issue 19): every row repeated `factor` times (all
// modalities and point_of_pixel); each point keeps the first copy of its row. `factor` >= 1.
RangeImage RepeatRows(const RangeImage& image, int factor);
// The same for one value per pixel of `image` (e.g. the motion prior's scores).
std::vector<float> RepeatRows(std::span<const float> per_pixel, int height, int width, int factor);

// Per point the value of its pixel (points that share a pixel get the pixel's value; points that
// could not be projected get `fallback`). `per_pixel` has image.pixels() entries.
template <typename T>
std::vector<T> BackProject(const RangeImage& image, std::span<const T> per_pixel, const T& fallback) {
  std::vector<T> out(image.pixel_of_point.size(), fallback);
  for (size_t i = 0; i < out.size(); ++i) {
    const int32_t px = image.pixel_of_point[i];
    if (px >= 0) out[i] = per_pixel[static_cast<size_t>(px)];
  }
  return out;
}

}  // namespace mapserver::dynamics
