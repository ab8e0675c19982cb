#include "server/core/dynamics/features.h"

#include <Eigen/Eigenvalues>
#include <algorithm>
#include <cmath>
#include <string>

namespace mapserver::dynamics {
namespace {

constexpr int kNumRadii = 3;

// Sums over a neighbour set of the offsets d = x_j - x_P, their outer products, the intensities
// and the distances |d|: everything f1..f12 and g1..g4 need, mergeable.
struct Moments {
  int count = 0;
  double sxx = 0, sxy = 0, sxz = 0, syy = 0, syz = 0, szz = 0;
  double sum_intensity = 0, sum_intensity_sq = 0;
  double sum_dist_m = 0, sum_dist_sq = 0;

  void Add(double dx, double dy, double dz, double dist_m, double intensity) {
    ++count;
    sxx += dx * dx;
    sxy += dx * dy;
    sxz += dx * dz;
    syy += dy * dy;
    syz += dy * dz;
    szz += dz * dz;
    sum_intensity += intensity;
    sum_intensity_sq += intensity * intensity;
    sum_dist_m += dist_m;
    sum_dist_sq += dist_m * dist_m;
  }
  void AddOffsetsOnly(double dx, double dy, double dz) {
    ++count;
    sxx += dx * dx;
    sxy += dx * dy;
    sxz += dx * dz;
    syy += dy * dy;
    syz += dy * dz;
    szz += dz * dz;
  }
  void Merge(const Moments& o) {
    count += o.count;
    sxx += o.sxx;
    sxy += o.sxy;
    sxz += o.sxz;
    syy += o.syy;
    syz += o.syz;
    szz += o.szz;
    sum_intensity += o.sum_intensity;
    sum_intensity_sq += o.sum_intensity_sq;
    sum_dist_m += o.sum_dist_m;
    sum_dist_sq += o.sum_dist_sq;
  }
};

// Unbiased variance from sums (1 / (m - 1), eq. 4.6 / 4.8); 0 below 2 samples.
double VarianceFromSums(double sum, double sum_sq, int m) {
  if (m < 2) return 0.0;
  const double mean = sum / m;
  return std::max(0.0, (sum_sq - mean * sum) / (m - 1));
}

// Eigen decomposition of the covariance about P (eq. 4.1), eigenvalues ascending.
struct SortedEigen {
  bool valid = false;
  Eigen::Vector3d values = Eigen::Vector3d::Zero();
  Eigen::Vector3d smallest = Eigen::Vector3d::Zero();  // oriented towards the sensor
};

SortedEigen Decompose(const Moments& m, const Eigen::Vector3d& p_sensor) {
  SortedEigen out;
  if (m.count < 3) return out;
  const double inv = 1.0 / (m.count - 1);
  Eigen::Matrix3d c;
  c << m.sxx, m.sxy, m.sxz, m.sxy, m.syy, m.syz, m.sxz, m.syz, m.szz;
  c *= inv;
  Eigen::SelfAdjointEigenSolver<Eigen::Matrix3d> solver;
  solver.computeDirect(c);
  out.values = solver.eigenvalues().cwiseMax(0.0);
  out.smallest = solver.eigenvectors().col(0);
  if (!out.values.allFinite() || !out.smallest.allFinite()) return SortedEigen{};
  if (out.smallest.dot(p_sensor) > 0.0) out.smallest = -out.smallest;
  out.valid = true;
  return out;
}

float Finite(double v) { return std::isfinite(v) ? static_cast<float>(v) : 0.f; }

// f1..f9 of one radius into out[0..8].
void FillRadiusFeatures(const Moments& m, const SortedEigen& eig, int window_points_outside,
                        double range_m, float* out) {
  const double sum = eig.values.sum();
  for (int k = 0; k < 3; ++k) out[k] = (eig.valid && sum > 0.0) ? Finite(eig.values[k] / sum) : 0.f;
  out[3] = m.count > 0 ? Finite(m.sum_intensity / m.count) : 0.f;
  out[4] = Finite(VarianceFromSums(m.sum_intensity, m.sum_intensity_sq, m.count));
  out[5] = m.count > 0 ? Finite(m.sum_dist_m / m.count) : 0.f;
  out[6] = Finite(VarianceFromSums(m.sum_dist_m, m.sum_dist_sq, m.count));
  out[7] = static_cast<float>(window_points_outside);
  out[8] = Finite(range_m);
}

void FillEigenvector(const SortedEigen& eig, float* out) {
  for (int k = 0; k < 3; ++k) out[k] = eig.valid ? Finite(eig.smallest[k]) : 0.f;
}

// g1..g4 from the covariance of all window neighbours.
void FillPixelNeighbourFeatures(const SortedEigen& eig, double range_m, float* out) {
  const double c = range_m * eig.values.sum();
  out[0] = eig.valid ? Finite(eig.smallest.z()) : 0.f;
  for (int k = 0; k < 3; ++k) out[1 + k] = (eig.valid && c > 0.0) ? Finite(eig.values[k] / c) : 0.f;
}

Status ValidateInputs(std::span<const PointXYZI> points_sensor, const RangeImage& image) {
  if (image.height <= 0 || image.width <= 0) {
    return InvalidArgumentError("image: expected height and width > 0");
  }
  if (image.point_of_pixel.size() != image.pixels()) {
    return InvalidArgumentError("image.point_of_pixel: expected height * width entries");
  }
  if (image.pixel_of_point.size() != points_sensor.size()) {
    return InvalidArgumentError("image.pixel_of_point: has " + std::to_string(image.pixel_of_point.size()) +
                                " entries for " + std::to_string(points_sensor.size()) +
                                " points; the image must be the projection of these points");
  }
  for (const int32_t p : image.point_of_pixel) {
    if (p >= static_cast<int32_t>(points_sensor.size())) {
      return InvalidArgumentError("image.point_of_pixel: index beyond the points");
    }
  }
  return Status::Ok();
}

// Per row, one pixel per block of `step` columns: the first non-empty one of the block.
std::vector<int32_t> SelectComputedPixels(const RangeImage& image, int step) {
  std::vector<int32_t> pixels;
  pixels.reserve(image.pixels() / static_cast<size_t>(step) + 1);
  for (int r = 0; r < image.height; ++r) {
    const int32_t base = r * image.width;
    for (int b = 0; b < image.width; b += step) {
      const int end = std::min(b + step, image.width);
      for (int c = b; c < end; ++c) {
        if (image.point_of_pixel[static_cast<size_t>(base + c)] >= 0) {
          pixels.push_back(base + c);
          break;
        }
      }
    }
  }
  return pixels;
}

// Per point the row of the nearest computed pixel in its own image row (ties: the left one).
std::vector<int32_t> AssignPointsToRows(const RangeImage& image, std::span<const int32_t> computed_pixels) {
  const size_t w = static_cast<size_t>(image.width);
  std::vector<int32_t> row_of_pixel(image.pixels(), -1);
  for (size_t i = 0; i < computed_pixels.size(); ++i) {
    row_of_pixel[static_cast<size_t>(computed_pixels[i])] = static_cast<int32_t>(i);
  }
  // Per pixel the nearest computed pixel's row within the image row: a left and a right sweep.
  std::vector<int32_t> nearest(image.pixels(), -1);
  std::vector<int> left_col(w), right_col(w);
  std::vector<int32_t> left_row(w), right_row(w);
  for (int r = 0; r < image.height; ++r) {
    const size_t base = static_cast<size_t>(r) * w;
    int last_col = -1;
    int32_t last_row = -1;
    for (size_t c = 0; c < w; ++c) {
      if (row_of_pixel[base + c] >= 0) {
        last_col = static_cast<int>(c);
        last_row = row_of_pixel[base + c];
      }
      left_col[c] = last_col;
      left_row[c] = last_row;
    }
    last_col = -1;
    last_row = -1;
    for (size_t c = w; c-- > 0;) {
      if (row_of_pixel[base + c] >= 0) {
        last_col = static_cast<int>(c);
        last_row = row_of_pixel[base + c];
      }
      right_col[c] = last_col;
      right_row[c] = last_row;
    }
    for (size_t c = 0; c < w; ++c) {
      const int ci = static_cast<int>(c);
      const bool has_left = left_col[c] >= 0, has_right = right_col[c] >= 0;
      if (has_left && (!has_right || ci - left_col[c] <= right_col[c] - ci)) {
        nearest[base + c] = left_row[c];
      } else if (has_right) {
        nearest[base + c] = right_row[c];
      }
    }
  }
  std::vector<int32_t> row_of_point(image.pixel_of_point.size(), -1);
  for (size_t i = 0; i < row_of_point.size(); ++i) {
    const int32_t px = image.pixel_of_point[i];
    if (px >= 0) row_of_point[i] = nearest[static_cast<size_t>(px)];
  }
  return row_of_point;
}

// The search window of one computed pixel, accumulated into radius shells and the whole window.
struct WindowMoments {
  std::array<Moments, kNumRadii> shells;  // shell k: r_{k-1} < d <= r_k
  Moments window;                         // all window neighbours (offsets only; C')
};

class WindowScanner {
 public:
  WindowScanner(std::span<const PointXYZI> points_sensor, const RangeImage& image, const FeatureOptions& options)
      : points_(points_sensor), image_(image), options_(options) {
    half_cols_ = std::min(options.window_half_cols, (image.width - 1) / 2);
    for (int k = 0; k < kNumRadii; ++k) radius_sq_[k] = options.radii_m[k] * options.radii_m[k];
  }

  void Scan(int32_t pixel, WindowMoments* out) const {
    *out = WindowMoments{};
    const int row = pixel / image_.width, col = pixel % image_.width;
    const PointXYZI& p = points_[static_cast<size_t>(image_.point_of_pixel[static_cast<size_t>(pixel)])];
    const int r_begin = std::max(0, row - options_.window_half_rows);
    const int r_end = std::min(image_.height - 1, row + options_.window_half_rows);
    for (int r = r_begin; r <= r_end; ++r) {
      const int32_t* owners = image_.point_of_pixel.data() + static_cast<ptrdiff_t>(r) * image_.width;
      for (int dc = -half_cols_; dc <= half_cols_; ++dc) {
        int c = col + dc;
        if (c < 0) c += image_.width;
        if (c >= image_.width) c -= image_.width;
        if (r == row && c == col) continue;
        const int32_t j = owners[c];
        if (j < 0) continue;
        const PointXYZI& q = points_[static_cast<size_t>(j)];
        const double dx = static_cast<double>(q.x) - static_cast<double>(p.x);
        const double dy = static_cast<double>(q.y) - static_cast<double>(p.y);
        const double dz = static_cast<double>(q.z) - static_cast<double>(p.z);
        const double d_sq = dx * dx + dy * dy + dz * dz;
        out->window.AddOffsetsOnly(dx, dy, dz);
        if (d_sq > radius_sq_[kNumRadii - 1]) continue;
        const int shell = d_sq <= radius_sq_[0] ? 0 : (d_sq <= radius_sq_[1] ? 1 : 2);
        const double intensity = std::isfinite(q.intensity) ? static_cast<double>(q.intensity) : 0.0;
        out->shells[static_cast<size_t>(shell)].Add(dx, dy, dz, std::sqrt(d_sq), intensity);
      }
    }
  }

 private:
  std::span<const PointXYZI> points_;
  const RangeImage& image_;
  const FeatureOptions& options_;
  int half_cols_ = 0;
  std::array<double, kNumRadii> radius_sq_{};
};

void ComputeRow(const PointXYZI& p, const WindowMoments& wm, float* out) {
  const Eigen::Vector3d p_sensor(static_cast<double>(p.x), static_cast<double>(p.y), static_cast<double>(p.z));
  const double range_m = p_sensor.norm();
  Moments within;
  for (int k = 0; k < kNumRadii; ++k) {
    within.Merge(wm.shells[static_cast<size_t>(k)]);
    const SortedEigen eig = Decompose(within, p_sensor);
    FillRadiusFeatures(within, eig, wm.window.count - within.count, range_m, out + k * kFeaturesPerRadius);
    if (k == 1) FillEigenvector(eig, out + kSmallestEigenvectorOffset);
  }
  FillPixelNeighbourFeatures(Decompose(wm.window, p_sensor), range_m, out + kPixelNeighbourOffset);
}

}  // namespace

Status FeatureOptions::Validate() const {
  const auto bad = [](const char* name, const std::string& want) {
    return InvalidArgumentError(std::string("features.") + name + ": expected " + want);
  };
  if (!(radii_m[0] > 0.0) || !(radii_m[1] > radii_m[0]) || !(radii_m[2] > radii_m[1]) ||
      !std::isfinite(radii_m[2])) {
    return bad("radii_m", "finite, increasing and > 0");
  }
  if (window_half_rows < 0 || window_half_rows > 32) return bad("window_half_rows", "0..32");
  if (window_half_cols < 0 || window_half_cols > 256) return bad("window_half_cols", "0..256");
  if (sample_step < 1 || sample_step > 64) return bad("sample_step", "1..64");
  return Status::Ok();
}

StatusOr<FeatureMatrix> ComputeFeatures(std::span<const PointXYZI> points_sensor, const RangeImage& image,
                                        const FeatureOptions& options) {
  MAPSERVER_RETURN_IF_ERROR(options.Validate());
  MAPSERVER_RETURN_IF_ERROR(ValidateInputs(points_sensor, image));
  const std::vector<int32_t> pixels = SelectComputedPixels(image, options.sample_step);
  FeatureMatrix m;
  m.rows = static_cast<int>(pixels.size());
  m.values.assign(pixels.size() * kNumPointFeatures, 0.f);
  m.point_of_row.assign(pixels.size(), -1);
  const WindowScanner scanner(points_sensor, image, options);
  WindowMoments wm;
  for (size_t i = 0; i < pixels.size(); ++i) {
    const int32_t owner = image.point_of_pixel[static_cast<size_t>(pixels[i])];
    m.point_of_row[i] = owner;
    scanner.Scan(pixels[i], &wm);
    ComputeRow(points_sensor[static_cast<size_t>(owner)], wm, m.values.data() + i * kNumPointFeatures);
  }
  m.row_of_point = AssignPointsToRows(image, pixels);
  return m;
}

std::vector<float> AppendPerPointValue(const FeatureMatrix& features, std::span<const float> per_point) {
  constexpr size_t kOut = kNumPointFeaturesWithMotion;
  std::vector<float> out(static_cast<size_t>(features.rows) * kOut);
  for (int r = 0; r < features.rows; ++r) {
    const auto row = features.Row(r);
    float* dst = out.data() + static_cast<size_t>(r) * kOut;
    std::copy(row.begin(), row.end(), dst);
    const int32_t p = features.point_of_row[static_cast<size_t>(r)];
    dst[kNumPointFeatures] = (p >= 0 && static_cast<size_t>(p) < per_point.size())
                                 ? per_point[static_cast<size_t>(p)]
                                 : 0.f;
  }
  return out;
}

std::array<float, 12> NeighbourhoodFeatures(const PointXYZI& point, std::span<const PointXYZI> neighbours,
                                            int window_points_outside) {
  Moments m;
  for (const PointXYZI& q : neighbours) {
    const double dx = static_cast<double>(q.x) - static_cast<double>(point.x);
    const double dy = static_cast<double>(q.y) - static_cast<double>(point.y);
    const double dz = static_cast<double>(q.z) - static_cast<double>(point.z);
    const double intensity = std::isfinite(q.intensity) ? static_cast<double>(q.intensity) : 0.0;
    m.Add(dx, dy, dz, std::sqrt(dx * dx + dy * dy + dz * dz), intensity);
  }
  const Eigen::Vector3d p_sensor(static_cast<double>(point.x), static_cast<double>(point.y),
                                 static_cast<double>(point.z));
  const SortedEigen eig = Decompose(m, p_sensor);
  std::array<float, 12> out{};
  FillRadiusFeatures(m, eig, window_points_outside, p_sensor.norm(), out.data());
  FillEigenvector(eig, out.data() + kFeaturesPerRadius);
  return out;
}

}  // namespace mapserver::dynamics
