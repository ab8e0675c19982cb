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

#include <span>
#include <string>

#include "server/core/dynamic_probabilities.h"
#include "server/core/pose.h"
#include "server/core/scan.h"
#include "server/core/status.h"

namespace mapserver::dynamics {

// One scan as the estimators see it.
struct DynamicsFrame {
  std::span<const PointXYZI> points_sensor;
  // Pose of the sensor in a fixed frame; the motion prior compares scans through it. Frames
  // without a pose (has_pose = false) get no motion evidence and reset the motion history.
  Transform3d T_map_sensor = Transform3d::Identity();
  bool has_pose = true;
  double timestamp_s = 0.0;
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
  const DynamicsStageTimes& last_stage_times() const { return times_; }

 protected:
  DynamicsStageTimes times_;
};

}  // namespace mapserver::dynamics
