// The per-frame pipeline of one robot (DESIGN §2): dynamics estimator -> pose -> map integration.
// One RobotPipeline per robot stream: it owns the robot's dynamics estimator (whose motion prior
// keeps that robot's history) and its pose tracker. The map is shared by every robot of a map and
// is safe to integrate into concurrently (MultiClassMap).
// Thread-safety: Process is not reentrant for one RobotPipeline; call it for one robot's frames in
// order (the ingest session does).
#pragma once

#include <memory>
#include <optional>
#include <string>

#include "server/core/dynamics/estimators.h"
#include "server/core/mapping/multi_class_map.h"
#include "server/pipeline/ingest_frame.h"

namespace mapserver::pipeline {

enum class PoseSource { kProvided, kLocalized, kOdometry };

struct FramePose {
  Transform3d T_map_base = Transform3d::Identity();
  Transform3d T_map_sensor = Transform3d::Identity();
  PoseSource source = PoseSource::kOdometry;
};

// The map pose of each frame: the provided T_map_sensor when the frame has one; otherwise the
// odometry chained from the last known map pose through the odometry frame's pose in the map,
// T_map_odom = T_map_base(last known) * inv(T_odom_base(last known)). A robot that never gave a
// pose maps in its odometry frame (T_map_odom = identity). The localizer (a later issue) plugs in
// as a third source.
class PoseTracker {
 public:
  FramePose Resolve(const IngestFrame& frame);
  const std::optional<FramePose>& last() const { return last_; }

 private:
  Transform3d T_map_odom_ = Transform3d::Identity();
  std::optional<FramePose> last_;
};

struct FrameResult {
  FramePose pose;
  mapping::IntegrationStats integration;
  dynamics::DynamicsStageTimes dynamics_times;
};

class RobotPipeline {
 public:
  // Builds the robot's estimator. Errors: those of MakeDynamicsEstimator.
  static StatusOr<std::unique_ptr<RobotPipeline>> Create(std::string robot_id, const dynamics::DynamicsConfig& config);

  // Estimates the per-point probabilities, resolves the pose and integrates the frame into `map`
  // (the commit uses `commit_threads`). Errors: INTERNAL from the estimator.
  StatusOr<FrameResult> Process(const IngestFrame& frame, mapping::MultiClassMap& map, int commit_threads = 1);

  const std::string& robot_id() const { return robot_id_; }
  const PoseTracker& poses() const { return poses_; }

 private:
  RobotPipeline(std::string robot_id, std::unique_ptr<dynamics::DynamicsEstimator> estimator)
      : robot_id_(std::move(robot_id)), estimator_(std::move(estimator)) {}
  std::string robot_id_;
  std::unique_ptr<dynamics::DynamicsEstimator> estimator_;
  PoseTracker poses_;
};

}  // namespace mapserver::pipeline
