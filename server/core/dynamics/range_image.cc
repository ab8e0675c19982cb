#include "server/core/dynamics/range_image.h"

#include <algorithm>
#include <cmath>
#include <numbers>
#include <string>

namespace mapserver::dynamics {

Status RangeImageConfig::Validate() const {
  if (height < 1 || height > 4096) return InvalidArgumentError("range_image.height: expected 1..4096, got " + std::to_string(height));
  if (width < 8 || width > 65536) return InvalidArgumentError("range_image.width: expected 8..65536, got " + std::to_string(width));
  if (!(std::isfinite(fov_up_deg) && std::isfinite(fov_down_deg) && fov_up_deg > fov_down_deg &&
        fov_up_deg <= 90.0 && fov_down_deg >= -90.0)) {
    return InvalidArgumentError("range_image.fov_up_deg/fov_down_deg: expected -90 <= down < up <= 90");
  }
  if (rows != kRowsFromElevation && rows != kRowsFromRingTopFirst && rows != kRowsFromRingBottomFirst) {
    return InvalidArgumentError("range_image.rows: expected elevation, ring_top_first or ring_bottom_first, got \"" +
                                rows + "\"");
  }
  return Status::Ok();
}

RangeImageProjector::RangeImageProjector(const RangeImageConfig& c)
    : height_(c.height),
      width_(c.width),
      up_rad_(c.fov_up_deg * std::numbers::pi / 180.0),
      fov_rad_((c.fov_up_deg - c.fov_down_deg) * std::numbers::pi / 180.0),
      ring_rows_(c.rows == kRowsFromRingTopFirst ? 1 : c.rows == kRowsFromRingBottomFirst ? 2 : 0) {}

int RangeImageProjector::Column(double x, double y) const {
  const double yaw = std::atan2(y, x);
  return std::clamp(static_cast<int>(std::floor(0.5 * (1.0 - yaw / std::numbers::pi) * width_)), 0, width_ - 1);
}

int32_t RangeImageProjector::PixelOfRing(double x, double y, double z, uint16_t ring, double* range_m) const {
  if (ring_rows_ == 0) return Pixel(x, y, z, range_m);
  if (!std::isfinite(x) || !std::isfinite(y) || !std::isfinite(z) || ring >= height_) return -1;
  const double r = std::sqrt(x * x + y * y + z * z);
  if (!(r > 0.0)) return -1;
  const int row = ring_rows_ == 1 ? ring : height_ - 1 - ring;
  *range_m = r;
  return row * width_ + Column(x, y);
}

int32_t RangeImageProjector::Pixel(double x, double y, double z, double* range_m) const {
  if (!std::isfinite(x) || !std::isfinite(y) || !std::isfinite(z)) return -1;
  const double r = std::sqrt(x * x + y * y + z * z);
  if (!(r > 0.0)) return -1;
  const double pitch = std::asin(std::clamp(z / r, -1.0, 1.0));
  const int col = Column(x, y);
  const int row = std::clamp(static_cast<int>(std::floor((up_rad_ - pitch) / fov_rad_ * height_)), 0, height_ - 1);
  *range_m = r;
  return row * width_ + col;
}

void ProjectRangesOnly(std::span<const PointXYZI> points, const Eigen::Isometry3d& T_image_points,
                       const RangeImageConfig& config, std::vector<float>* range_m) {
  const RangeImageProjector projector(config);
  range_m->assign(static_cast<size_t>(config.height) * static_cast<size_t>(config.width), 0.f);
  const Eigen::Matrix3d R = T_image_points.linear();
  const Eigen::Vector3d t = T_image_points.translation();
  for (const PointXYZI& p : points) {
    const Eigen::Vector3d q = R * Eigen::Vector3d(p.x, p.y, p.z) + t;
    double r = 0.0;
    const int32_t px = projector.Pixel(q.x(), q.y(), q.z(), &r);
    if (px < 0) continue;
    float& slot = (*range_m)[static_cast<size_t>(px)];
    if (slot == 0.f || static_cast<float>(r) < slot) slot = static_cast<float>(r);
  }
}

StatusOr<int> Hdl64RowsPerBeam(int beams) {
  const int rows = RangeImageConfig{}.height;
  if (beams < 1 || beams > rows || rows % beams != 0) {
    return InvalidArgumentError("beams: " + std::to_string(beams) + " does not divide the HDL-64's " +
                                std::to_string(rows) + " rings");
  }
  return rows / beams;
}

std::vector<size_t> PointsOfEveryNthRow(std::span<const PointXYZI> points_sensor, int keep_every,
                                        const RangeImageConfig& image) {
  const RangeImageProjector projector(image);
  std::vector<size_t> kept;
  for (size_t i = 0; i < points_sensor.size(); ++i) {
    const PointXYZI& p = points_sensor[i];
    double range_m = 0.0;
    const int32_t pixel = projector.Pixel(p.x, p.y, p.z, &range_m);
    if (pixel >= 0 && (pixel / image.width) % keep_every == 0) kept.push_back(i);
  }
  return kept;
}

double RangeImage::ShareOfPointsOwningTheirPixel() const {
  size_t projected = 0, owners = 0;
  for (size_t i = 0; i < pixel_of_point.size(); ++i) {
    const int32_t px = pixel_of_point[i];
    if (px < 0) continue;
    ++projected;
    if (point_of_pixel[static_cast<size_t>(px)] == static_cast<int32_t>(i)) ++owners;
  }
  return projected ? static_cast<double>(owners) / static_cast<double>(projected) : 0.0;
}

StatusOr<RangeImage> ProjectToRangeImage(std::span<const PointXYZI> points, const RangeImageConfig& c,
                                         std::span<const uint16_t> rings) {
  MAPSERVER_RETURN_IF_ERROR(c.Validate());
  const bool use_rings = c.rows != kRowsFromElevation && rings.size() == points.size();
  RangeImage img;
  img.height = c.height;
  img.width = c.width;
  const size_t n_px = img.pixels();
  img.point_of_pixel.assign(n_px, -1);
  img.pixel_of_point.assign(points.size(), -1);
  img.points_in_pixel.assign(n_px, 0);
  img.range_m.assign(n_px, 0.f);
  img.intensity.assign(n_px, 0.f);
  img.height_m.assign(n_px, 0.f);
  img.range_diff.assign(n_px, 0.f);
  const RangeImageProjector projector(c);
  std::vector<double> sum_i(n_px, 0.0), sum_z(n_px, 0.0);
  for (size_t i = 0; i < points.size(); ++i) {
    const PointXYZI& p = points[i];
    double r = 0.0;
    const int32_t pixel = use_rings ? projector.PixelOfRing(p.x, p.y, p.z, rings[i], &r) : projector.Pixel(p.x, p.y, p.z, &r);
    if (pixel < 0) continue;
    const double z = p.z;
    const size_t px = static_cast<size_t>(pixel);
    img.pixel_of_point[i] = static_cast<int32_t>(px);
    if (img.points_in_pixel[px] < UINT16_MAX) ++img.points_in_pixel[px];
    sum_i[px] += static_cast<double>(p.intensity);
    sum_z[px] += z;
    if (img.point_of_pixel[px] < 0 || r < static_cast<double>(img.range_m[px])) {  // eq. 5.1: the closest point
      img.point_of_pixel[px] = static_cast<int32_t>(i);
      img.range_m[px] = static_cast<float>(r);
    }
  }
  // Means over every point of the pixel (eq. 5.2 and the height modality); counts are exact
  // below 65535 points per pixel, far beyond any real sensor.
  for (size_t px = 0; px < n_px; ++px) {
    if (img.points_in_pixel[px] == 0) continue;
    img.intensity[px] = static_cast<float>(sum_i[px] / img.points_in_pixel[px]);
    img.height_m[px] = static_cast<float>(sum_z[px] / img.points_in_pixel[px]);
  }
  // eq. 5.3 over the eight neighbours; columns wrap around (the azimuth is cyclic), rows do not.
  // The thesis normalises by 8 - 1; where some neighbours are empty or outside the image, the
  // present ones (n >= 2) are normalised by n - 1.
  for (int row = 0; row < c.height; ++row) {
    for (int col = 0; col < c.width; ++col) {
      const size_t px = static_cast<size_t>(row) * static_cast<size_t>(c.width) + static_cast<size_t>(col);
      if (img.points_in_pixel[px] == 0) continue;
      const double r0 = static_cast<double>(img.range_m[px]);
      double sum = 0.0;
      int n = 0;
      for (int dr = -1; dr <= 1; ++dr) {
        const int rr = row + dr;
        if (rr < 0 || rr >= c.height) continue;
        for (int dc = -1; dc <= 1; ++dc) {
          if (dr == 0 && dc == 0) continue;
          const int cc = (col + dc + c.width) % c.width;
          const size_t q = static_cast<size_t>(rr) * static_cast<size_t>(c.width) + static_cast<size_t>(cc);
          if (img.points_in_pixel[q] == 0) continue;
          const double d = r0 - static_cast<double>(img.range_m[q]);
          sum += d * d;
          ++n;
        }
      }
      img.range_diff[px] = n >= 2 ? static_cast<float>(sum / (n - 1)) : 0.f;
    }
  }
  return img;
}

namespace {

template <typename T>
std::vector<T> RepeatRowsOf(std::span<const T> per_pixel, size_t height, size_t width, size_t factor) {
  std::vector<T> out(per_pixel.size() * factor);
  for (size_t r = 0; r < height; ++r) {
    for (size_t t = 0; t < factor; ++t) {
      std::copy_n(per_pixel.begin() + static_cast<std::ptrdiff_t>(r * width), width,
                  out.begin() + static_cast<std::ptrdiff_t>((r * factor + t) * width));
    }
  }
  return out;
}

}  // namespace

std::vector<float> RepeatRows(std::span<const float> per_pixel, int height, int width, int factor) {
  return RepeatRowsOf(per_pixel, static_cast<size_t>(height), static_cast<size_t>(width),
                      static_cast<size_t>(std::max(factor, 1)));
}

RangeImage RepeatRows(const RangeImage& image, int factor) {
  const auto h = static_cast<size_t>(image.height), w = static_cast<size_t>(image.width);
  const auto f = static_cast<size_t>(std::max(factor, 1));
  RangeImage out;
  out.height = image.height * static_cast<int>(f);
  out.width = image.width;
  out.point_of_pixel = RepeatRowsOf<int32_t>(image.point_of_pixel, h, w, f);
  out.points_in_pixel = RepeatRowsOf<uint16_t>(image.points_in_pixel, h, w, f);
  out.range_m = RepeatRowsOf<float>(image.range_m, h, w, f);
  out.intensity = RepeatRowsOf<float>(image.intensity, h, w, f);
  out.height_m = RepeatRowsOf<float>(image.height_m, h, w, f);
  out.range_diff = RepeatRowsOf<float>(image.range_diff, h, w, f);
  out.pixel_of_point = image.pixel_of_point;
  for (int32_t& px : out.pixel_of_point) {
    if (px < 0) continue;
    const auto row = static_cast<size_t>(px) / w, col = static_cast<size_t>(px) % w;
    px = static_cast<int32_t>(row * f * w + col);
  }
  return out;
}

}  // namespace mapserver::dynamics
