// The one interface through which every scan gets its per-point dynamic-object probabilities
// {p_static, p_movable, p_moving} (thesis ch. 4, 5, 7.3.1) before it enters the map.
//
// Estimators: all-static (trivial), diffseq (motion prior only: static vs moving), forest
// (34-value features + random forest, ch. 4.3; 2-class static/dynamic or 3-class with the motion
// prior), cnn (encoder-decoder on range-image modalities incl. precompMotion, ch. 5.3 / 7.3.1),
// combined (mean of the 2-class forest and the motion prior, ch. 4.4). See estimators.h for the
// factory.
//
// Thread-safety: an estimator instance keeps per-sensor history (previous scans for the motion
// prior) and is NOT thread-safe; use one instance per robot stream, frames in time order.
#pragma once

#include <memory>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include "common/dynamic_probabilities.h"
#include "common/pose.h"
#include "common/scan.h"
#include "common/status.h"

namespace mapserver::dynamics {

// One scan as the estimators see it.
struct DynamicsFrame {
  std::span<const PointXYZI> points_sensor;
  // Pose of the sensor in a fixed frame; the motion prior compares scans through it. Frames
  // without a pose (has_pose = false) get no motion evidence and reset the motion history.
  Transform3d T_map_sensor = Transform3d::Identity();
  bool has_pose = true;
  double timestamp_s = 0.0;
  // The laser ring of each point (ScanFrame.rings), or empty; the projection takes its rows from
  // them when RangeImageConfig::rows says so.
  std::span<const uint16_t> rings = {};
};

// Wall time of the last Estimate call by stage (thesis Fig. 5.2) [ms]; stages an estimator does
// not have stay 0.
struct DynamicsStageTimes {
  double range_image_ms = 0.0;      // projection into the range image
  double modalities_ms = 0.0;       // range / intensity / height / rangeDiff
  double motion_prior_ms = 0.0;     // diffSeq against the previous scan and keyframes
  double features_ms = 0.0;         // the 34-value feature vectors
  double inference_ms = 0.0;        // forest / CNN
  double back_projection_ms = 0.0;  // per-pixel results to every point
  double total_ms() const {
    return range_image_ms + modalities_ms + motion_prior_ms + features_ms + inference_ms +
           back_projection_ms;
  }
};

// One earlier scan a motion prior compares later scans with (motion_prior.h): its sensor pose,
// time and, per pixel of its own range image, the closest range around.
struct MotionReference {
  Transform3d T_map_sensor = Transform3d::Identity();
  double timestamp_s = 0.0;
  std::vector<float> nearest_range_m;
};

// What an estimator remembers of earlier scans: the motion prior's previous scan and
// keyframes. Its parts are immutable and shared, so copying a history is cheap; a pipeline keeps
// one per frame and stores the one its map has applied, so that a restarted server continues
// with exactly the history the frames were estimated with (exact recovery).
struct EstimatorHistory {
  std::shared_ptr<const MotionReference> previous;                 // null: none
  std::vector<std::shared_ptr<const MotionReference>> keyframes;  // oldest first
  bool operator==(const EstimatorHistory& other) const;
};

// A versioned binary form of a history (little-endian), and back. DATA_LOSS naming what is
// malformed.
std::string EncodeEstimatorHistory(const EstimatorHistory& history);
StatusOr<EstimatorHistory> DecodeEstimatorHistory(std::string_view bytes);

class DynamicsEstimator {
 public:
  virtual ~DynamicsEstimator() = default;
  // The name it is selected by ("all-static", "diffseq", "forest", "forest-3class", "cnn",
  // "combined").
  virtual std::string Name() const = 0;
  // One entry per point of `frame`, in point order; every entry IsValid(). Errors:
  // INVALID_ARGUMENT for an unusable frame; INTERNAL when a model fails.
  virtual StatusOr<DynamicProbabilitiesPerPoint> Estimate(const DynamicsFrame& frame) = 0;
  // Forgets the history (a new sequence or a jump in the pose).
  virtual void Reset() {}
  // The history the next frames' estimates depend on (empty for estimators without one), and
  // its restoration: after RestoreHistory(History()) of another instance of the same estimator,
  // both give the same probabilities for the same frames.
  virtual EstimatorHistory History() const { return {}; }
  virtual void RestoreHistory(EstimatorHistory history) { (void)history; }
  const DynamicsStageTimes& last_stage_times() const { return times_; }

 protected:
  DynamicsStageTimes times_;
};

}  // namespace mapserver::dynamics
