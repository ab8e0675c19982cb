#include "server/pipeline/robot_pipeline.h"

namespace mapserver::pipeline {

FramePose PoseTracker::Resolve(const IngestFrame& frame) {
  FramePose pose;
  if (frame.T_map_sensor) {
    pose.T_map_sensor = *frame.T_map_sensor;
    pose.T_map_base = pose.T_map_sensor * frame.T_base_sensor.inverse();
    pose.source = PoseSource::kProvided;
    T_map_odom_ = pose.T_map_base * frame.T_odom_base.inverse();
  } else {
    pose.T_map_base = T_map_odom_ * frame.T_odom_base;
    pose.T_map_sensor = pose.T_map_base * frame.T_base_sensor;
    pose.source = PoseSource::kOdometry;
  }
  last_ = pose;
  return pose;
}

StatusOr<std::unique_ptr<RobotPipeline>> RobotPipeline::Create(std::string robot_id,
                                                               const dynamics::DynamicsConfig& config) {
  StatusOr<std::unique_ptr<dynamics::DynamicsEstimator>> estimator = dynamics::MakeDynamicsEstimator(config);
  if (!estimator.ok()) return estimator.status();
  return std::unique_ptr<RobotPipeline>(new RobotPipeline(std::move(robot_id), std::move(*estimator)));
}

StatusOr<FrameResult> RobotPipeline::Process(const IngestFrame& frame, mapping::MultiClassMap& map,
                                             int commit_threads) {
  FrameResult result;
  result.pose = poses_.Resolve(frame);
  dynamics::DynamicsFrame dyn{frame.points_sensor, result.pose.T_map_sensor, true, frame.timestamp_s};
  StatusOr<DynamicProbabilitiesPerPoint> probabilities = estimator_->Estimate(dyn);
  if (!probabilities.ok()) return probabilities.status();
  result.dynamics_times = estimator_->last_stage_times();
  mapping::ScanInput input;
  input.points_sensor = frame.points_sensor;
  input.probabilities = *probabilities;
  input.T_map_sensor = result.pose.T_map_sensor;
  result.integration = map.Integrate(input, commit_threads);
  return result;
}

}  // namespace mapserver::pipeline
