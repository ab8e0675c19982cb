// Difference-based motion prior (thesis ch. 4.4 baseline `diffSeq`, ch. 7.4.2 `precompMotion`).
//
// The current scan is compared, on range-image level and through the poses, with the previous
// scan and with older keyframes. Each reference keeps its own range image (ranges only, in its
// own sensor frame); every current point is transformed into the reference's frame and looked up
// there. A point whose pixel neighbourhood (3 x 9 by default) in the reference shows free space
// clearly beyond it (every reference range there exceeds the point's range by a margin growing
// with range) stood where the reference's rays passed through: evidence of motion. Testing along the reference's own rays
// (not the current ones) keeps sparse reference rings on the ground from looking like free space
// after the robot moved several metres. A point's score in [0, 1] is its strongest evidence over
// the references. Only the point owning a pixel (the closest) is tested, and the pixel's score is
// its score; points sharing the pixel get the same (PerPoint).
//
// Thread-safety: keeps history; one instance per sensor stream, frames in time order.
#pragma once

#include <deque>
#include <memory>
#include <span>
#include <vector>

#include "server/core/dynamics/estimator.h"
#include "server/core/dynamics/range_image.h"

namespace mapserver::dynamics {

struct MotionPriorOptions {
  // Keyframes: a new one once the sensor moved this far or this much time passed since the last.
  double keyframe_distance_m = 2.0;
  double keyframe_interval_s = 0.5;
  int max_keyframes = 3;
  // Free-space margin: a reference range must exceed the current one by
  // margin_m + margin_per_m * range to count as seen-through.
  double margin_m = 0.3;
  double margin_per_m = 0.02;
  // Free space this far beyond the margin gives score 1 (linear ramp from 0).
  double full_score_m = 1.0;
  // Reference neighbourhood searched around a point's pixel (half sizes): thin objects (posts,
  // poles) shift by a column or two between scans through pose and sweep-timing errors.
  int neighbourhood_half_rows = 1;
  int neighbourhood_half_cols = 4;
  // Points farther than this get no evidence (sparse, noisy returns).
  double max_range_m = 60.0;
  Status Validate() const;
};

class MotionPrior {
 public:
  MotionPrior(const MotionPriorOptions& options, const RangeImageConfig& image_config);

  // Per pixel of `image` (the current frame's range image, same config) the motion score in
  // [0, 1] (0 in empty pixels and without references); then remembers the frame as the previous
  // scan and, when due, as a keyframe. A frame without a pose gets all zeros and resets.
  std::vector<float> ScorePixels(const DynamicsFrame& frame, const RangeImage& image);

  // Per point: the score of its pixel (points without a pixel: 0).
  static std::vector<float> PerPoint(const RangeImage& image, std::span<const float> pixel_scores);

  void Reset();
  size_t references() const;  // previous scan + keyframes held now

  // The references as an EstimatorHistory (shared, immutable), and back.
  EstimatorHistory History() const;
  void Restore(EstimatorHistory history);

 private:
  // A MotionReference's nearest_range_m: per pixel of its own range image the closest range in
  // the search neighbourhood (0: fewer than 2 returns there), computed once when the scan is
  // remembered.
  using Reference = MotionReference;
  void AccumulateEvidence(const DynamicsFrame& frame, const RangeImage& image, const Reference& ref,
                          std::vector<float>* pixel_scores) const;
  MotionPriorOptions options_;
  RangeImageConfig image_config_;
  std::deque<std::shared_ptr<const Reference>> keyframes_;  // oldest first
  std::shared_ptr<const Reference> previous_;               // null: none
};

}  // namespace mapserver::dynamics
