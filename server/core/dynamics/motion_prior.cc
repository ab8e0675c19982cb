#include "server/core/dynamics/motion_prior.h"

#include <algorithm>
#include <cmath>
#include <string>

namespace mapserver::dynamics {

Status MotionPriorOptions::Validate() const {
  const auto bad = [](const char* name, const std::string& want) {
    return InvalidArgumentError(std::string("motion_prior.") + name + ": expected " + want);
  };
  if (!(keyframe_distance_m > 0.0)) return bad("keyframe_distance_m", "> 0");
  if (!(keyframe_interval_s > 0.0)) return bad("keyframe_interval_s", "> 0");
  if (max_keyframes < 0 || max_keyframes > 16) return bad("max_keyframes", "0..16");
  if (!(margin_m >= 0.0) || !std::isfinite(margin_m)) return bad("margin_m", "a finite value >= 0");
  if (!(margin_per_m >= 0.0) || !std::isfinite(margin_per_m)) return bad("margin_per_m", "a finite value >= 0");
  if (!(full_score_m > 0.0) || !std::isfinite(full_score_m)) return bad("full_score_m", "a finite value > 0");
  if (!(max_range_m > 0.0)) return bad("max_range_m", "> 0");
  if (neighbourhood_half_rows < 0 || neighbourhood_half_rows > 8) return bad("neighbourhood_half_rows", "0..8");
  if (neighbourhood_half_cols < 0 || neighbourhood_half_cols > 16) return bad("neighbourhood_half_cols", "0..16");
  return Status::Ok();
}

MotionPrior::MotionPrior(const MotionPriorOptions& options, const RangeImageConfig& image_config)
    : options_(options), image_config_(image_config) {}

void MotionPrior::Reset() {
  keyframes_.clear();
  has_previous_ = false;
  previous_ = Reference{};
}

size_t MotionPrior::references() const { return keyframes_.size() + (has_previous_ ? 1 : 0); }

namespace {

// Per pixel the closest non-empty range in the (2 half_rows + 1) x (2 half_cols + 1)
// neighbourhood (columns wrap around), or 0 where it holds fewer than 2 returns. Separable: a
// horizontal pass, then a vertical one.
std::vector<float> NeighbourhoodNearest(const std::vector<float>& range_m, int h, int w, int half_rows,
                                        int half_cols) {
  const size_t n = static_cast<size_t>(h) * static_cast<size_t>(w);
  std::vector<float> row_min(n, 0.f);
  std::vector<uint8_t> row_count(n, 0);
  for (int r = 0; r < h; ++r) {
    const float* in = range_m.data() + static_cast<size_t>(r) * static_cast<size_t>(w);
    float* out_min = row_min.data() + static_cast<size_t>(r) * static_cast<size_t>(w);
    uint8_t* out_count = row_count.data() + static_cast<size_t>(r) * static_cast<size_t>(w);
    for (int c = 0; c < w; ++c) {
      float m = 0.f;
      int k = 0;
      for (int dc = -half_cols; dc <= half_cols; ++dc) {
        int cc = c + dc;
        if (cc < 0) cc += w;
        if (cc >= w) cc -= w;
        const float v = in[cc];
        if (v <= 0.f) continue;
        if (k == 0 || v < m) m = v;
        ++k;
      }
      out_min[c] = m;
      out_count[c] = static_cast<uint8_t>(k);
    }
  }
  std::vector<float> nearest(n, 0.f);
  for (int r = 0; r < h; ++r) {
    for (int c = 0; c < w; ++c) {
      float m = 0.f;
      int k = 0;
      for (int dr = -half_rows; dr <= half_rows; ++dr) {
        const int rr = r + dr;
        if (rr < 0 || rr >= h) continue;
        const size_t q = static_cast<size_t>(rr) * static_cast<size_t>(w) + static_cast<size_t>(c);
        if (row_count[q] == 0) continue;
        if (k == 0 || row_min[q] < m) m = row_min[q];
        k += row_count[q];
      }
      nearest[static_cast<size_t>(r) * static_cast<size_t>(w) + static_cast<size_t>(c)] = k >= 2 ? m : 0.f;
    }
  }
  return nearest;
}

}  // namespace

void MotionPrior::AccumulateEvidence(const DynamicsFrame& frame, const RangeImage& image, const Reference& ref,
                                     std::vector<float>* pixel_scores) const {
  const RangeImageProjector projector(image_config_);
  const Transform3d T_ref_cur = ref.T_map_sensor.inverse() * frame.T_map_sensor;
  const Eigen::Matrix3d R = T_ref_cur.linear();
  const Eigen::Vector3d t = T_ref_cur.translation();
  const MotionPriorOptions& o = options_;
  const size_t pixels = image.pixels();
  // Only the point owning each pixel is tested: the pixel's score is its owner's, and every
  // consumer (the CNN channel, the 3-class forest's feature) reads per-pixel scores.
  for (size_t px_cur = 0; px_cur < pixels; ++px_cur) {
    const int32_t owner = image.point_of_pixel[px_cur];
    if (owner < 0) continue;
    const float own_range = image.range_m[px_cur];
    if (static_cast<double>(own_range) > o.max_range_m) continue;
    const PointXYZI& p = frame.points_sensor[static_cast<size_t>(owner)];
    const Eigen::Vector3d q = R * Eigen::Vector3d(p.x, p.y, p.z) + t;
    double r = 0.0;
    const int32_t px = projector.Pixel(q.x(), q.y(), q.z(), &r);
    if (px < 0) continue;
    const float nearest = ref.nearest_range_m[static_cast<size_t>(px)];
    if (nearest <= 0.f) continue;  // fewer than 2 reference returns around
    const double margin = o.margin_m + o.margin_per_m * r;
    const double beyond = static_cast<double>(nearest) - r - margin;
    if (beyond <= 0.0) continue;
    const float evidence = static_cast<float>(std::min(1.0, beyond / o.full_score_m));
    float& s = (*pixel_scores)[px_cur];
    s = std::max(s, evidence);
  }
}

std::vector<float> MotionPrior::ScorePixels(const DynamicsFrame& frame, const RangeImage& image) {
  std::vector<float> score(image.pixels(), 0.f);
  if (!frame.has_pose) {
    Reset();
    return score;
  }
  if (image.height != image_config_.height || image.width != image_config_.width ||
      image.pixel_of_point.size() != frame.points_sensor.size()) {
    return score;  // not this frame's image in this configuration: no evidence, history kept
  }
  if (has_previous_) AccumulateEvidence(frame, image, previous_, &score);
  for (const Reference& k : keyframes_) {
    if (has_previous_ && k.timestamp_s == previous_.timestamp_s) continue;  // the same scan
    AccumulateEvidence(frame, image, k, &score);
  }

  // Remember this frame: its own ranges are the image's (same configuration).
  Reference current{frame.T_map_sensor, frame.timestamp_s,
                    NeighbourhoodNearest(image.range_m, image.height, image.width, options_.neighbourhood_half_rows,
                                         options_.neighbourhood_half_cols)};
  bool keyframe_due = options_.max_keyframes > 0;
  if (keyframe_due && !keyframes_.empty()) {
    const Reference& last = keyframes_.back();
    const double moved = (frame.T_map_sensor.translation() - last.T_map_sensor.translation()).norm();
    keyframe_due = moved >= options_.keyframe_distance_m ||
                   frame.timestamp_s - last.timestamp_s >= options_.keyframe_interval_s;
  }
  if (keyframe_due) {
    keyframes_.push_back(current);
    while (keyframes_.size() > static_cast<size_t>(options_.max_keyframes)) keyframes_.pop_front();
  }
  previous_ = std::move(current);
  has_previous_ = true;
  return score;
}

std::vector<float> MotionPrior::PerPoint(const RangeImage& image, std::span<const float> pixel_scores) {
  return BackProject<float>(image, pixel_scores, 0.f);
}

}  // namespace mapserver::dynamics
