#include "server/core/localization/distance_field.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <fstream>
#include <limits>
#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

namespace mapserver::localization {
namespace {

constexpr char kMagic[8] = {'M', 'S', 'D', 'F', 'v', '0', '0', '2'};  // v002: + road headings
constexpr double kPi = 3.14159265358979323846;

uint8_t HeadingCode(const Eigen::Vector2d& from, const Eigen::Vector2d& to) {
  double a = std::atan2(to.y() - from.y(), to.x() - from.x());
  if (a < 0.0) a += kPi;
  if (a >= kPi) a -= kPi;
  return static_cast<uint8_t>(1 + std::lround(a / kPi * 254.0));
}

struct FileHeader {
  char magic[8];
  int32_t width;
  int32_t height;
  double resolution_m;
  double origin_x_m;
  double origin_y_m;
  uint32_t layers;
  float outside_m;
};

}  // namespace

std::vector<std::vector<Eigen::Vector2d>> RoadPolylines(const planning::RoadGraph& graph, uint8_t layers) {
  std::vector<std::vector<Eigen::Vector2d>> out;
  for (const planning::RoadEdge& e : graph.edges) {
    if ((e.layers & layers) != 0 && !e.shape_map.empty()) out.push_back(e.shape_map);
  }
  return out;
}

StatusOr<DistanceField> DistanceField::Build(const planning::RoadGraph& graph, const DistanceFieldOptions& options) {
  return BuildFromPolylines(RoadPolylines(graph, options.layers), options);
}

StatusOr<DistanceField> DistanceField::BuildFromPolylines(const std::vector<std::vector<Eigen::Vector2d>>& roads_map,
                                                          const DistanceFieldOptions& options) {
  if (!(options.resolution_m > 0.0) || !std::isfinite(options.resolution_m)) {
    return InvalidArgumentError("resolution_m: must be a positive number");
  }
  if (!(options.margin_m >= 0.0) || !std::isfinite(options.margin_m)) {
    return InvalidArgumentError("margin_m: must be a non-negative number");
  }
  Eigen::AlignedBox2d region = options.bounds_map;
  if (region.isEmpty()) {
    for (const auto& road : roads_map) {
      for (const Eigen::Vector2d& p : road) region.extend(p);
    }
  }
  if (region.isEmpty()) return InvalidArgumentError("bounds_map: empty and there are no roads of the layers");
  const double res = options.resolution_m;
  const Eigen::Vector2d lo = region.min() - Eigen::Vector2d::Constant(options.margin_m);
  const Eigen::Vector2d hi = region.max() + Eigen::Vector2d::Constant(options.margin_m);
  const double wd = std::ceil((hi.x() - lo.x()) / res);
  const double hd = std::ceil((hi.y() - lo.y()) / res);
  if (wd * hd > static_cast<double>(options.max_cells) || wd > 1e6 || hd > 1e6) {
    return ResourceExhaustedError("distance field of " + std::to_string(wd) + " x " + std::to_string(hd) +
                                  " cells exceeds max_cells " + std::to_string(options.max_cells));
  }
  DistanceField f;
  f.width_ = std::max(1, static_cast<int>(wd));
  f.height_ = std::max(1, static_cast<int>(hd));
  f.resolution_m_ = res;
  f.origin_map_ = lo;
  f.layers_ = options.layers;

  // 0 = road, 255 = free; cell centres sit on integer OpenCV pixel coordinates.
  cv::Mat roads(f.height_, f.width_, CV_8UC1, cv::Scalar(255));
  constexpr int kShift = 8;
  constexpr double kScale = 1 << kShift;
  auto to_px = [&](const Eigen::Vector2d& p) {
    return cv::Point(static_cast<int>(std::lround(((p.x() - lo.x()) / res - 0.5) * kScale)),
                     static_cast<int>(std::lround(((p.y() - lo.y()) / res - 0.5) * kScale)));
  };
  // The headings of the road pixels, drawn along (a junction keeps the last road drawn).
  cv::Mat headings(f.height_, f.width_, CV_8UC1, cv::Scalar(0));
  bool any_road = false;
  for (const auto& road : roads_map) {
    if (road.size() == 1) {
      const cv::Point p = to_px(road[0]);
      cv::line(roads, p, p, cv::Scalar(0), 1, cv::LINE_8, kShift);
      any_road = true;
    }
    for (size_t i = 1; i < road.size(); ++i) {
      cv::line(roads, to_px(road[i - 1]), to_px(road[i]), cv::Scalar(0), 1, cv::LINE_8, kShift);
      cv::line(headings, to_px(road[i - 1]), to_px(road[i]), cv::Scalar(HeadingCode(road[i - 1], road[i])), 1,
               cv::LINE_8, kShift);
      any_road = true;
    }
  }
  f.dist_m_.assign(static_cast<size_t>(f.width_) * static_cast<size_t>(f.height_), 0.f);
  cv::Mat dist(f.height_, f.width_, CV_32FC1, f.dist_m_.data());
  if (!any_road || cv::countNonZero(roads == 0) == 0) {
    // No road in the raster: every cell is "far"; use the raster diagonal.
    const float far = static_cast<float>(std::hypot(f.width_, f.height_) * res);
    dist.setTo(cv::Scalar(far));
  } else {
    cv::distanceTransform(roads, dist, cv::DIST_L2, cv::DIST_MASK_PRECISE, CV_32F);
    // distanceTransform may reallocate; copy back when it did.
    if (dist.data != reinterpret_cast<uchar*>(f.dist_m_.data())) {
      std::memcpy(f.dist_m_.data(), dist.ptr<float>(0), f.dist_m_.size() * sizeof(float));
    }
    const float scale = static_cast<float>(res);
    for (float& d : f.dist_m_) d *= scale;
    // The closest road pixel of every cell (a discrete Voronoi diagram; the precise transform has
    // no labels, the 5x5 mask's nearest pixel is as good for a direction) and its heading.
    cv::Mat approx, labels;
    cv::distanceTransform(roads, approx, labels, cv::DIST_L2, cv::DIST_MASK_5, cv::DIST_LABEL_PIXEL);
    double max_label = 0.0;
    cv::minMaxLoc(labels, nullptr, &max_label);
    std::vector<uint8_t> by_label(static_cast<size_t>(max_label) + 1, 0);
    for (int y = 0; y < f.height_; ++y) {
      const uchar* road_row = roads.ptr<uchar>(y);
      const uchar* heading_row = headings.ptr<uchar>(y);
      const int* label_row = labels.ptr<int>(y);
      for (int x = 0; x < f.width_; ++x) {
        if (road_row[x] == 0 && label_row[x] >= 0) by_label[static_cast<size_t>(label_row[x])] = heading_row[x];
      }
    }
    f.heading_code_.resize(f.dist_m_.size());
    for (int y = 0; y < f.height_; ++y) {
      const int* label_row = labels.ptr<int>(y);
      for (int x = 0; x < f.width_; ++x) {
        const int l = label_row[x];
        f.heading_code_[static_cast<size_t>(y) * static_cast<size_t>(f.width_) + static_cast<size_t>(x)] =
            l >= 0 && static_cast<size_t>(l) < by_label.size() ? by_label[static_cast<size_t>(l)] : 0;
      }
    }
  }
  f.outside_m_ = *std::max_element(f.dist_m_.begin(), f.dist_m_.end());
  return f;
}

float DistanceField::BilinearM(const Eigen::Vector2d& p_map) const {
  if (!Contains(p_map)) return outside_m_;
  // Continuous coordinates with cell centres on integers.
  const double fx = std::clamp((p_map.x() - origin_map_.x()) / resolution_m_ - 0.5, 0.0, width_ - 1.0);
  const double fy = std::clamp((p_map.y() - origin_map_.y()) / resolution_m_ - 0.5, 0.0, height_ - 1.0);
  const int x0 = static_cast<int>(fx);
  const int y0 = static_cast<int>(fy);
  const int x1 = std::min(x0 + 1, width_ - 1);
  const int y1 = std::min(y0 + 1, height_ - 1);
  const double ax = fx - x0;
  const double ay = fy - y0;
  auto at = [&](int x, int y) {
    return static_cast<double>(dist_m_[static_cast<size_t>(y) * static_cast<size_t>(width_) + static_cast<size_t>(x)]);
  };
  const double top = at(x0, y0) * (1.0 - ax) + at(x1, y0) * ax;
  const double bottom = at(x0, y1) * (1.0 - ax) + at(x1, y1) * ax;
  return static_cast<float>(top * (1.0 - ay) + bottom * ay);
}

std::optional<double> DistanceField::RoadHeadingRad(const Eigen::Vector2d& p_map) const {
  if (heading_code_.empty() || !Contains(p_map)) return std::nullopt;
  const size_t fx = static_cast<size_t>((p_map.x() - origin_map_.x()) / resolution_m_);
  const size_t fy = static_cast<size_t>((p_map.y() - origin_map_.y()) / resolution_m_);
  const uint8_t code = heading_code_[fy * static_cast<size_t>(width_) + fx];
  if (code == 0) return std::nullopt;
  return static_cast<double>(code - 1) / 254.0 * kPi;
}

Status DistanceField::Save(const std::string& path) const {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  if (!out) return UnavailableError(path + ": cannot open for writing");
  FileHeader h{};
  std::memcpy(h.magic, kMagic, sizeof(kMagic));
  h.width = width_;
  h.height = height_;
  h.resolution_m = resolution_m_;
  h.origin_x_m = origin_map_.x();
  h.origin_y_m = origin_map_.y();
  h.layers = layers_;
  h.outside_m = outside_m_;
  out.write(reinterpret_cast<const char*>(&h), sizeof(h));
  out.write(reinterpret_cast<const char*>(dist_m_.data()), static_cast<std::streamsize>(dist_m_.size() * sizeof(float)));
  const uint8_t has_headings = heading_code_.empty() ? 0 : 1;
  out.write(reinterpret_cast<const char*>(&has_headings), 1);
  out.write(reinterpret_cast<const char*>(heading_code_.data()), static_cast<std::streamsize>(heading_code_.size()));
  out.flush();
  if (!out) return UnavailableError(path + ": write failed");
  return Status::Ok();
}

StatusOr<DistanceField> DistanceField::Load(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return NotFoundError(path + ": cannot open the distance field");
  FileHeader h{};
  in.read(reinterpret_cast<char*>(&h), sizeof(h));
  if (!in || std::memcmp(h.magic, kMagic, sizeof(kMagic)) != 0) {
    return DataLossError(path + ": not a distance field file (bad header)");
  }
  if (h.width <= 0 || h.height <= 0 || !(h.resolution_m > 0.0) ||
      static_cast<int64_t>(h.width) * h.height > 1'000'000'000) {
    return DataLossError(path + ": bad distance field header");
  }
  DistanceField f;
  f.width_ = h.width;
  f.height_ = h.height;
  f.resolution_m_ = h.resolution_m;
  f.origin_map_ = {h.origin_x_m, h.origin_y_m};
  f.layers_ = static_cast<uint8_t>(h.layers);
  f.outside_m_ = h.outside_m;
  f.dist_m_.resize(static_cast<size_t>(h.width) * static_cast<size_t>(h.height));
  in.read(reinterpret_cast<char*>(f.dist_m_.data()), static_cast<std::streamsize>(f.dist_m_.size() * sizeof(float)));
  if (!in) return DataLossError(path + ": truncated distance field");
  uint8_t has_headings = 0;
  in.read(reinterpret_cast<char*>(&has_headings), 1);
  if (!in || has_headings > 1) return DataLossError(path + ": truncated distance field (road headings)");
  if (has_headings == 1) {
    std::string codes(f.dist_m_.size(), '\0');
    in.read(codes.data(), static_cast<std::streamsize>(codes.size()));
    if (!in) return DataLossError(path + ": truncated distance field (road headings)");
    f.heading_code_.assign(codes.begin(), codes.end());
  }
  return f;
}

double DistanceToPolylinesM(const Eigen::Vector2d& p, const std::vector<std::vector<Eigen::Vector2d>>& roads) {
  double best = std::numeric_limits<double>::infinity();
  for (const auto& road : roads) {
    if (road.size() == 1) best = std::min(best, (p - road[0]).norm());
    for (size_t i = 1; i < road.size(); ++i) {
      const Eigen::Vector2d a = road[i - 1];
      const Eigen::Vector2d ab = road[i] - a;
      const double len2 = ab.squaredNorm();
      const double t = len2 > 0.0 ? std::clamp((p - a).dot(ab) / len2, 0.0, 1.0) : 0.0;
      best = std::min(best, (p - (a + t * ab)).norm());
    }
  }
  return best;
}

}  // namespace mapserver::localization
