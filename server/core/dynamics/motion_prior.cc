#include "server/core/dynamics/motion_prior.h"

#include <algorithm>
#include <bit>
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
  previous_.reset();
}

size_t MotionPrior::references() const { return keyframes_.size() + (previous_ != nullptr ? 1 : 0); }

EstimatorHistory MotionPrior::History() const {
  EstimatorHistory history;
  history.previous = previous_;
  history.keyframes.assign(keyframes_.begin(), keyframes_.end());
  return history;
}

void MotionPrior::Restore(EstimatorHistory history) {
  previous_ = std::move(history.previous);
  keyframes_.assign(history.keyframes.begin(), history.keyframes.end());
}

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
  if (previous_ != nullptr) AccumulateEvidence(frame, image, *previous_, &score);
  for (const auto& k : keyframes_) {
    if (previous_ != nullptr && k->timestamp_s == previous_->timestamp_s) continue;  // the same scan
    AccumulateEvidence(frame, image, *k, &score);
  }

  // Remember this frame: its own ranges are the image's (same configuration). Immutable from
  // here on, so a history snapshot can share it.
  auto current = std::make_shared<const Reference>(
      Reference{frame.T_map_sensor, frame.timestamp_s,
                NeighbourhoodNearest(image.range_m, image.height, image.width, options_.neighbourhood_half_rows,
                                     options_.neighbourhood_half_cols)});
  bool keyframe_due = options_.max_keyframes > 0;
  if (keyframe_due && !keyframes_.empty()) {
    const Reference& last = *keyframes_.back();
    const double moved = (frame.T_map_sensor.translation() - last.T_map_sensor.translation()).norm();
    keyframe_due = moved >= options_.keyframe_distance_m ||
                   frame.timestamp_s - last.timestamp_s >= options_.keyframe_interval_s;
  }
  if (keyframe_due) {
    keyframes_.push_back(current);
    while (keyframes_.size() > static_cast<size_t>(options_.max_keyframes)) keyframes_.pop_front();
  }
  previous_ = std::move(current);
  return score;
}

std::vector<float> MotionPrior::PerPoint(const RangeImage& image, std::span<const float> pixel_scores) {
  return BackProject<float>(image, pixel_scores, 0.f);
}

namespace {

constexpr char kHistoryMagic[] = "EH1";

void PutU64(uint64_t v, std::string* out) {
  for (int i = 0; i < 8; ++i) out->push_back(static_cast<char>((v >> (8 * i)) & 0xffu));
}
void PutF64(double v, std::string* out) { PutU64(std::bit_cast<uint64_t>(v), out); }

class Reader {
 public:
  explicit Reader(std::string_view bytes) : bytes_(bytes) {}
  bool U64(uint64_t* v) {
    if (at_ + 8 > bytes_.size()) return false;
    *v = 0;
    for (size_t i = 0; i < 8; ++i) *v |= static_cast<uint64_t>(static_cast<unsigned char>(bytes_[at_ + i])) << (8 * i);
    at_ += 8;
    return true;
  }
  bool F64(double* v) {
    uint64_t bits = 0;
    if (!U64(&bits)) return false;
    *v = std::bit_cast<double>(bits);
    return true;
  }
  bool Floats(size_t n, std::vector<float>* out) {
    if (n > (bytes_.size() - at_) / 4) return false;
    out->resize(n);
    for (size_t i = 0; i < n; ++i) {
      uint32_t bits = 0;
      for (size_t b = 0; b < 4; ++b) bits |= static_cast<uint32_t>(static_cast<unsigned char>(bytes_[at_ + b])) << (8 * b);
      (*out)[i] = std::bit_cast<float>(bits);
      at_ += 4;
    }
    return true;
  }
  bool Magic(std::string_view magic) {
    if (bytes_.substr(at_, magic.size()) != magic) return false;
    at_ += magic.size();
    return true;
  }
  bool done() const { return at_ == bytes_.size(); }

 private:
  std::string_view bytes_;
  size_t at_ = 0;
};

void PutReference(const MotionReference& r, std::string* out) {
  for (int row = 0; row < 3; ++row) {
    for (int col = 0; col < 4; ++col) PutF64(r.T_map_sensor.matrix()(row, col), out);
  }
  PutF64(r.timestamp_s, out);
  PutU64(r.nearest_range_m.size(), out);
  for (float v : r.nearest_range_m) {
    const uint32_t bits = std::bit_cast<uint32_t>(v);
    for (int b = 0; b < 4; ++b) out->push_back(static_cast<char>((bits >> (8 * b)) & 0xffu));
  }
}

bool ReadReference(Reader& in, std::shared_ptr<const MotionReference>* out) {
  MotionReference r;
  Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
  for (int row = 0; row < 3; ++row) {
    for (int col = 0; col < 4; ++col) {
      if (!in.F64(&m(row, col))) return false;
    }
  }
  r.T_map_sensor.matrix() = m;
  uint64_t n = 0;
  if (!in.F64(&r.timestamp_s) || !in.U64(&n) || !in.Floats(static_cast<size_t>(n), &r.nearest_range_m)) return false;
  *out = std::make_shared<const MotionReference>(std::move(r));
  return true;
}

bool SameReference(const std::shared_ptr<const MotionReference>& a, const std::shared_ptr<const MotionReference>& b) {
  if (a == nullptr || b == nullptr) return a == b;
  return a->T_map_sensor.matrix() == b->T_map_sensor.matrix() && a->timestamp_s == b->timestamp_s &&
         a->nearest_range_m == b->nearest_range_m;
}

}  // namespace

bool EstimatorHistory::operator==(const EstimatorHistory& other) const {
  if (!SameReference(previous, other.previous) || keyframes.size() != other.keyframes.size()) return false;
  for (size_t i = 0; i < keyframes.size(); ++i) {
    if (!SameReference(keyframes[i], other.keyframes[i])) return false;
  }
  return true;
}

std::string EncodeEstimatorHistory(const EstimatorHistory& history) {
  std::string out = kHistoryMagic;
  PutU64(history.previous != nullptr ? 1 : 0, &out);
  if (history.previous != nullptr) PutReference(*history.previous, &out);
  PutU64(history.keyframes.size(), &out);
  for (const auto& k : history.keyframes) {
    // A keyframe that is also the previous scan is written once (its index marks it).
    const bool is_previous = k == history.previous;
    PutU64(is_previous ? 1 : 0, &out);
    if (!is_previous) PutReference(*k, &out);
  }
  return out;
}

StatusOr<EstimatorHistory> DecodeEstimatorHistory(std::string_view bytes) {
  const auto malformed = [](const char* what) {
    return DataLossError(std::string("estimator history: malformed ") + what);
  };
  Reader in(bytes);
  if (!in.Magic(kHistoryMagic)) return malformed("header (not a history of this version)");
  EstimatorHistory history;
  uint64_t has_previous = 0;
  if (!in.U64(&has_previous) || has_previous > 1) return malformed("previous flag");
  if (has_previous == 1 && !ReadReference(in, &history.previous)) return malformed("previous scan");
  uint64_t keyframes = 0;
  if (!in.U64(&keyframes) || keyframes > 64) return malformed("keyframe count");
  for (uint64_t i = 0; i < keyframes; ++i) {
    uint64_t is_previous = 0;
    if (!in.U64(&is_previous) || is_previous > 1) return malformed("keyframe flag");
    if (is_previous == 1) {
      if (history.previous == nullptr) return malformed("keyframe (names a missing previous scan)");
      history.keyframes.push_back(history.previous);
      continue;
    }
    std::shared_ptr<const MotionReference> k;
    if (!ReadReference(in, &k)) return malformed("keyframe");
    history.keyframes.push_back(std::move(k));
  }
  if (!in.done()) return malformed("end (trailing bytes)");
  return history;
}

}  // namespace mapserver::dynamics
