// Evaluation of per-point dynamic-object probabilities against labelled real scans (thesis
// ch. 4.4, 5.4.4, 7.4.2): per-class IoU (eq. 2.11) of the argmax, the confusion matrix, and the
// precision-recall curve of "dynamic" (p_movable + p_moving) against static with its equal-error
// point. 2-class data sets (static / dynamic truth) are scored on static vs dynamic only.
// Thread-safety: plain value types and pure functions.
#pragma once

#include <array>
#include <cstddef>
#include <cstdint>
#include <optional>
#include <span>
#include <string>
#include <vector>

#include "common/dynamic_probabilities.h"
#include "common/status.h"

namespace mapserver::eval {

// Counts accumulated over scans.
class DynamicsScore {
 public:
  static constexpr int kBins = 1000;  // score histogram resolution for the PR curve
  explicit DynamicsScore(bool two_class) : two_class_(two_class) {}

  // Adds the labelled points of one scan (`labelled`[i] != 0).
  void Add(std::span<const DynamicProbabilities> estimate, std::span<const DynamicType> truth,
           std::span<const uint8_t> labelled);

  bool two_class() const { return two_class_; }
  size_t points() const { return points_; }
  // confusion[truth][predicted]; in 2-class mode index 1 means "dynamic" (movable or moving).
  const std::array<std::array<size_t, 3>, 3>& confusion() const { return confusion_; }
  // eq. 2.11 per class: TP / (TP + FP + FN); 2 entries in 2-class mode.
  std::vector<double> Iou() const;

  struct PrPoint {
    double threshold = 0.0;
    double precision = 0.0;
    double recall = 0.0;
    bool defined = true;  // false where nothing is predicted dynamic (precision by convention)
  };
  // Dynamic-vs-static PR curve, one point per threshold from high to low (kBins + 1 points).
  std::vector<PrPoint> PrCurve() const;
  // The equal-error point: where the curve crosses precision = recall (interpolated between
  // thresholds); none for a degenerate curve (e.g. every score equal).
  std::optional<PrPoint> EqualErrorPoint() const;
  // Area under the PR curve (step interpolation, precision at each recall increase).
  double AveragePrecision() const;

 private:
  bool two_class_;
  size_t points_ = 0;
  std::array<std::array<size_t, 3>, 3> confusion_{};
  std::array<size_t, kBins> dynamic_hist_{};  // truly dynamic points by score bin
  std::array<size_t, kBins> static_hist_{};
};

// A PR-curve plot (PNG via OpenCV): one curve per name, precision over recall, a legend.
struct PrCurveSeries {
  std::string name;
  std::vector<DynamicsScore::PrPoint> curve;
};
Status WritePrCurvePng(const std::string& path, const std::string& title, const std::vector<PrCurveSeries>& series);

}  // namespace mapserver::eval
