// Training samples of the range-image CNN (thesis ch. 5.3, 5.4.2, 7.3.1, 7.4.2): per scan the
// modality planes (range_diff, intensity, height, range, precomp_motion) and the per-pixel label
// (0 static, 1 movable, 2 moving, 3 ignore), optionally seen from a shifted sensor origin.
// Shared by export_cnn_dataset and the tests, so that the C++ side of the parity test builds its
// input exactly as the exported files were built.
// Thread-safety: pure functions on values.
#pragma once

#include <array>
#include <cstdint>
#include <string>
#include <vector>

#include "readers/labelled_scans.h"
#include "server/core/dynamics/range_image.h"

namespace mapserver::training {

// Channel order of the exported input files; the model json picks a subset by name.
inline constexpr std::array<const char*, 5> kCnnExportChannels = {"range_diff", "intensity", "height", "range",
                                                                  "precomp_motion"};
inline constexpr uint8_t kIgnoreLabel = 3;

// Per scan (in the order given, which must be time order) the motion prior per point of the
// unshifted scan (MotionPrior with default options and `config`); scans without a pose get zeros.
std::vector<std::vector<float>> MotionPerPointInTimeOrder(const std::vector<readers::LabelledScan>& scans,
                                                          const dynamics::RangeImageConfig& config);

struct CnnSample {
  dynamics::RangeImage image;
  std::vector<float> motion_pixels;  // precomp_motion per pixel (of the point owning the pixel)
  std::vector<uint8_t> labels;       // per pixel, kIgnoreLabel for empty / unlabelled
};

// Projects `scan` with the sensor origin moved by `origin_shift_sensor_m` (sensor frame, metres;
// zero = the scan as recorded, ch. 5.4.2) and labels each pixel with the truth of the point owning
// it. `motion_per_point` (one per point of the scan) follows each point.
StatusOr<CnnSample> BuildCnnSample(const readers::LabelledScan& scan, const std::vector<float>& motion_per_point,
                                   const Eigen::Vector3d& origin_shift_sensor_m,
                                   const dynamics::RangeImageConfig& config);

// The five planes in kCnnExportChannels order, C x H x W.
std::vector<float> ExportPlanes(const CnnSample& sample);

// A scan of a sensor with fewer beams, derived from a real HDL-64 scan (issue 19): each point's
// ring is taken as its row in the 64-row range image of `hdl64` (its elevation, binned evenly over
// the vertical field of view), and only the points of every `keep_every`-th ring are kept (2: a
// 32-beam, 4: a 16-beam scan of the same field of view), with their truth, labels, objects and
// probabilities. Points that do not project are dropped. `keep_every` >= 1.
readers::LabelledScan KeepEveryNthRing(const readers::LabelledScan& scan, int keep_every, const dynamics::RangeImageConfig& hdl64);

}  // namespace mapserver::training
