#include "tests/eval/dynamics_eval.h"

#include <algorithm>
#include <cmath>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

namespace mapserver::eval {

void DynamicsScore::Add(std::span<const DynamicProbabilities> estimate, std::span<const DynamicType> truth,
                        std::span<const uint8_t> labelled) {
  for (size_t i = 0; i < truth.size(); ++i) {
    if (!labelled[i]) continue;
    const DynamicProbabilities& p = estimate[i];
    int t = static_cast<int>(truth[i]);
    int e = static_cast<int>(p.MostLikely());
    const float dyn = p.p_movable + p.p_moving;
    if (two_class_) {
      t = t == 0 ? 0 : 1;
      e = dyn > p.p_static ? 1 : 0;
    }
    ++confusion_[static_cast<size_t>(t)][static_cast<size_t>(e)];
    const int bin = std::clamp(static_cast<int>(dyn * static_cast<float>(kBins)), 0, kBins - 1);
    if (truth[i] == DynamicType::kStatic) {
      ++static_hist_[static_cast<size_t>(bin)];
    } else {
      ++dynamic_hist_[static_cast<size_t>(bin)];
    }
    ++points_;
  }
}

std::vector<double> DynamicsScore::Iou() const {
  const size_t k = two_class_ ? 2 : 3;
  std::vector<double> iou(k, 0.0);
  for (size_t c = 0; c < k; ++c) {
    size_t tp = confusion_[c][c], fp = 0, fn = 0;
    for (size_t o = 0; o < k; ++o) {
      if (o == c) continue;
      fp += confusion_[o][c];
      fn += confusion_[c][o];
    }
    const size_t denom = tp + fp + fn;
    iou[c] = denom ? static_cast<double>(tp) / static_cast<double>(denom) : 0.0;
  }
  return iou;
}

std::vector<DynamicsScore::PrPoint> DynamicsScore::PrCurve() const {
  size_t total_dynamic = 0;
  for (size_t n : dynamic_hist_) total_dynamic += n;
  std::vector<PrPoint> curve;
  curve.reserve(kBins + 1);
  size_t tp = 0, fp = 0;
  // Threshold above every bin: nothing predicted dynamic (precision 1 by convention).
  curve.push_back({1.0, 1.0, 0.0, false});
  for (int b = kBins - 1; b >= 0; --b) {
    tp += dynamic_hist_[static_cast<size_t>(b)];
    fp += static_hist_[static_cast<size_t>(b)];
    PrPoint p;
    p.threshold = static_cast<double>(b) / kBins;
    p.precision = tp + fp ? static_cast<double>(tp) / static_cast<double>(tp + fp) : 1.0;
    p.defined = tp + fp > 0;
    p.recall = total_dynamic ? static_cast<double>(tp) / static_cast<double>(total_dynamic) : 0.0;
    curve.push_back(p);
  }
  return curve;
}

std::optional<DynamicsScore::PrPoint> DynamicsScore::EqualErrorPoint() const {
  const std::vector<PrPoint> curve = PrCurve();
  // From high thresholds (precision above recall) down: the first step where precision - recall
  // changes sign, interpolated linearly between its two ends.
  for (size_t i = 1; i < curve.size(); ++i) {
    const PrPoint& a = curve[i - 1];
    const PrPoint& b = curve[i];
    const double da = a.precision - a.recall, db = b.precision - b.recall;
    if (a.precision == 0.0 && a.recall == 0.0) continue;  // only false positives so far: no information
    if (a.defined && b.defined && da >= 0.0 && db <= 0.0) {
      const double t = da - db > 0.0 ? da / (da - db) : 0.0;
      PrPoint p;
      p.threshold = a.threshold + t * (b.threshold - a.threshold);
      p.precision = a.precision + t * (b.precision - a.precision);
      p.recall = a.recall + t * (b.recall - a.recall);
      return p;
    }
  }
  return std::nullopt;
}

double DynamicsScore::AveragePrecision() const {
  const std::vector<PrPoint> curve = PrCurve();
  double ap = 0.0, last_recall = 0.0;
  for (const PrPoint& p : curve) {
    ap += (p.recall - last_recall) * p.precision;
    last_recall = p.recall;
  }
  return ap;
}

Status WritePrCurvePng(const std::string& path, const std::string& title, const std::vector<PrCurveSeries>& series) {
  constexpr int kW = 640, kH = 520, kLeft = 60, kRight = 20, kTop = 40, kBottom = 50;
  cv::Mat img(kH, kW, CV_8UC3, cv::Scalar(255, 255, 255));
  const int pw = kW - kLeft - kRight, ph = kH - kTop - kBottom;
  const auto to_px = [&](double recall, double precision) {
    return cv::Point(kLeft + static_cast<int>(std::lround(recall * pw)),
                     kTop + static_cast<int>(std::lround((1.0 - precision) * ph)));
  };
  for (int i = 0; i <= 10; ++i) {
    const double v = i / 10.0;
    cv::line(img, to_px(v, 0), to_px(v, 1), cv::Scalar(225, 225, 225), 1);
    cv::line(img, to_px(0, v), to_px(1, v), cv::Scalar(225, 225, 225), 1);
    char label[8];
    std::snprintf(label, sizeof label, "%.1f", v);
    cv::putText(img, label, to_px(v, 0) + cv::Point(-10, 18), cv::FONT_HERSHEY_SIMPLEX, 0.4, cv::Scalar(0, 0, 0), 1);
    cv::putText(img, label, to_px(0, v) + cv::Point(-35, 4), cv::FONT_HERSHEY_SIMPLEX, 0.4, cv::Scalar(0, 0, 0), 1);
  }
  cv::rectangle(img, to_px(0, 1), to_px(1, 0), cv::Scalar(0, 0, 0), 1);
  cv::line(img, to_px(0, 0), to_px(1, 1), cv::Scalar(180, 180, 180), 1);  // equal error line
  cv::putText(img, title, cv::Point(kLeft, 25), cv::FONT_HERSHEY_SIMPLEX, 0.5, cv::Scalar(0, 0, 0), 1);
  cv::putText(img, "recall", cv::Point(kLeft + pw / 2 - 20, kH - 12), cv::FONT_HERSHEY_SIMPLEX, 0.45, cv::Scalar(0, 0, 0), 1);
  cv::putText(img, "precision", cv::Point(2, kTop - 8), cv::FONT_HERSHEY_SIMPLEX, 0.45, cv::Scalar(0, 0, 0), 1);
  // BGR: blue, green, red, purple, orange, grey, cyan, brown.
  const cv::Scalar colours[] = {{200, 60, 20}, {30, 140, 30},  {20, 20, 210},  {160, 40, 160},
                                {0, 140, 230}, {90, 90, 90},   {200, 190, 0},  {40, 80, 140}};
  // Legend in the lower left, where PR curves rarely run, on a white box.
  const int legend_rows = static_cast<int>(series.size());
  cv::rectangle(img, cv::Point(kLeft + 8, kTop + ph - 12 - 20 * legend_rows), cv::Point(kLeft + 200, kTop + ph - 6),
                cv::Scalar(255, 255, 255), cv::FILLED);
  for (size_t s = 0; s < series.size(); ++s) {
    const cv::Scalar colour = colours[s % std::size(colours)];
    std::vector<cv::Point> pts;
    for (const DynamicsScore::PrPoint& p : series[s].curve) {
      if (p.recall > 0.0) pts.push_back(to_px(p.recall, p.precision));
    }
    if (pts.size() >= 2) cv::polylines(img, pts, false, colour, 2, cv::LINE_AA);
    const cv::Point legend(kLeft + 14, kTop + ph - 20 * legend_rows + 20 * static_cast<int>(s) - 4);
    cv::line(img, legend, legend + cv::Point(25, 0), colour, 2);
    cv::putText(img, series[s].name, legend + cv::Point(32, 5), cv::FONT_HERSHEY_SIMPLEX, 0.45, cv::Scalar(0, 0, 0), 1);
  }
  try {
    if (!cv::imwrite(path, img)) return InternalError(path + ": could not write the PNG");
  } catch (const cv::Exception& e) {
    return InternalError(path + ": " + e.what());
  }
  return Status::Ok();
}

}  // namespace mapserver::eval
