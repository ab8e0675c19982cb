// The 34-value hierarchical point feature vector of thesis ch. 4.3.1 (eq. 4.1-4.13).
//
// Per point P: for each radius r0 < r1 < r2 (0.2 / 0.35 / 0.5 m) the neighbours within r found in
// a range-image search window around P's pixel give f1..f9 (normalised eigenvalues of the
// covariance, mean and variance of intensity, mean and variance of the distances to P, the number
// of window points outside the radius, the range of P); f10..f12 are the components of the
// smallest eigenvector at r1; g1..g4 come from the covariance of the window's pixel neighbours
// (z of the smallest eigenvector, eigenvalues normalised by range times their sum).
// Layout: [f1..f9 @ r0, f1..f9 @ r1, f1..f9 @ r2, f10..f12 @ r1, g1..g4] = 9*3 + 3 + 4 = 34.
//
// Decisions where the thesis leaves room:
// - Neighbours are the points owning the pixels of the search window (columns wrap around in
//   azimuth, rows are clipped), P itself excluded. The covariance is taken about P, as eq. 4.1
//   writes it (not about the neighbours' mean), both for C (radius) and C' (window).
// - Eigenvalues are sorted ASCENDING: f1 (g2) is the smallest, so a plane gives f1 ~ 0 and a line
//   f1 ~ f2 ~ 0. The smallest eigenvector (f10..f12, and g1 its z) is oriented towards the sensor
//   (v . x_P <= 0) so that its sign is defined.
// - Degenerate neighbourhoods: means (f4, f6) need 1 neighbour, variances (f5, f7; 1/(m-1)) need
//   2, eigen values and vector (f1..f3, f10..f12; g1..g4) need 3; below that the values are 0.
//   f8 and f9 are always set. Every value is finite.
// - Sampling: per row, one pixel per block of `sample_step` columns is computed: the block's first
//   column, or when that pixel is empty the next non-empty pixel of the block. So every row with a
//   point has computed pixels, and row_of_point is -1 only for points without a pixel.
//
// Thread-safety: pure functions on values.
#pragma once

#include <array>
#include <cstdint>
#include <span>
#include <vector>

#include "server/core/dynamics/range_image.h"
#include "common/scan.h"
#include "common/status.h"

namespace mapserver::dynamics {

inline constexpr int kNumPointFeatures = 34;
// The 3-class forest's input: the 34 features and the motion prior score of the row's point.
inline constexpr int kNumPointFeaturesWithMotion = kNumPointFeatures + 1;

// Offsets into the 34 values (f1..f9 of radius k start at k * 9).
inline constexpr int kFeaturesPerRadius = 9;
inline constexpr int kSmallestEigenvectorOffset = 27;  // f10..f12 @ r1
inline constexpr int kPixelNeighbourOffset = 30;       // g1..g4

struct FeatureOptions {
  std::array<double, 3> radii_m{0.2, 0.35, 0.5};
  // Range-image search window around the point's pixel (half sizes in rows and columns).
  int window_half_rows = 3;
  int window_half_cols = 8;
  // Features are computed for every `sample_step`-th column of the image (thesis: "every i-th
  // pixel"); the other points take the features of the nearest computed pixel in their row.
  int sample_step = 2;
  Status Validate() const;
};

// Features for the points of one scan. Rows are computed pixels; points map to rows.
struct FeatureMatrix {
  int rows = 0;
  std::vector<float> values;          // rows * kNumPointFeatures, row-major
  std::vector<int32_t> row_of_point;  // per point of the scan: its row, or -1 (not projected)
  std::vector<int32_t> point_of_row;  // per row: the point the features were computed for
  std::span<const float> Row(int r) const {
    return {values.data() + static_cast<size_t>(r) * kNumPointFeatures, kNumPointFeatures};
  }
};

// `image` must be the projection of exactly `points_sensor` (same order).
StatusOr<FeatureMatrix> ComputeFeatures(std::span<const PointXYZI> points_sensor, const RangeImage& image,
                                        const FeatureOptions& options);

// Per row the 34 features followed by `per_point[point_of_row[r]]` (rows x 35, row-major): the
// 3-class classifier's input with the motion prior score. `per_point` has one value per point.
std::vector<float> AppendPerPointValue(const FeatureMatrix& features, std::span<const float> per_point);

// The 12 neighbourhood values f1..f12 of one point from an explicit neighbour set (exposed for
// tests: a plane gives one near-zero eigenvalue, a line two). `window_points_outside` is f8.
std::array<float, 12> NeighbourhoodFeatures(const PointXYZI& point, std::span<const PointXYZI> neighbours,
                                            int window_points_outside);

}  // namespace mapserver::dynamics
