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

void MotionPrior::AccumulateEvidence(const DynamicsFrame& frame, const Reference& ref) {
  const RangeImageProjector projector(image_config_);
  const Transform3d T_ref_cur = ref.T_map_sensor.inverse() * frame.T_map_sensor;
  const Eigen::Matrix3d R = T_ref_cur.linear();
  const Eigen::Vector3d t = T_ref_cur.translation();
  const int h = image_config_.height, w = image_config_.width;
  const MotionPriorOptions& o = options_;
  for (size_t i = 0; i < frame.points_sensor.size(); ++i) {
    const PointXYZI& p = frame.points_sensor[i];
    const double own_range = std::sqrt(static_cast<double>(p.x * p.x + p.y * p.y + p.z * p.z));
    if (!(own_range > 0.0) || own_range > o.max_range_m) continue;
    const Eigen::Vector3d q = R * Eigen::Vector3d(p.x, p.y, p.z) + t;
    double r = 0.0;
    const int32_t px = projector.Pixel(q.x(), q.y(), q.z(), &r);
    if (px < 0) continue;
    const int row = px / w, col = px % w;
    // The closest reference return in the neighbourhood: every one of them must lie
    // clearly beyond the point, which keeps edges and grazing ground quiet.
    float nearest = 0.f;
    int observed = 0;
    for (int dr = -o.neighbourhood_half_rows; dr <= o.neighbourhood_half_rows; ++dr) {
      const int rr = row + dr;
      if (rr < 0 || rr >= h) continue;
      for (int dc = -o.neighbourhood_half_cols; dc <= o.neighbourhood_half_cols; ++dc) {
        const int cc = (col + dc + w) % w;
        const float v = ref.range_m[static_cast<size_t>(rr) * static_cast<size_t>(w) + static_cast<size_t>(cc)];
        if (v <= 0.f) continue;
        if (observed == 0 || v < nearest) nearest = v;
        ++observed;
      }
    }
    if (observed < 2) continue;
    const double margin = o.margin_m + o.margin_per_m * r;
    const double beyond = static_cast<double>(nearest) - r - margin;
    if (beyond <= 0.0) continue;
    const float evidence = static_cast<float>(std::min(1.0, beyond / o.full_score_m));
    point_scores_[i] = std::max(point_scores_[i], evidence);
  }
}


std::vector<float> MotionPrior::ScorePixels(const DynamicsFrame& frame, const RangeImage& image) {
  std::vector<float> score(image.pixels(), 0.f);
  point_scores_.assign(frame.points_sensor.size(), 0.f);
  if (!frame.has_pose) {
    Reset();
    return score;
  }
  if (image.height != image_config_.height || image.width != image_config_.width ||
      image.pixel_of_point.size() != frame.points_sensor.size()) {
    return score;  // not this frame's image in this configuration: no evidence, history kept
  }
  if (has_previous_) AccumulateEvidence(frame, previous_);
  for (const Reference& k : keyframes_) {
    if (has_previous_ && k.timestamp_s == previous_.timestamp_s) continue;  // the same scan
    AccumulateEvidence(frame, k);
  }
  for (size_t px = 0; px < score.size(); ++px) {
    const int32_t owner = image.point_of_pixel[px];
    if (owner >= 0 && static_cast<size_t>(owner) < point_scores_.size()) score[px] = point_scores_[static_cast<size_t>(owner)];
  }

  // Remember this frame: its own ranges are the image's (same configuration).
  Reference current{frame.T_map_sensor, frame.timestamp_s, image.range_m};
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
