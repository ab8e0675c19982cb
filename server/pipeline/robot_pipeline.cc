#include "server/pipeline/robot_pipeline.h"

namespace mapserver::pipeline {

namespace {

// The planar motion of the base between two odometry poses, in the first base frame.
localization::OdometryDelta PlanarDelta(const Transform3d& T_odom_base0, const Transform3d& T_odom_base1) {
  const Transform3d T_base0_base1 = T_odom_base0.inverse() * T_odom_base1;
  return {T_base0_base1.translation().x(), T_base0_base1.translation().y(), YawRad(T_base0_base1)};
}

// `T` with its x, y and yaw replaced by `planar` (z, roll and pitch kept).
Transform3d WithPlanarPose(const Transform3d& T, const localization::Pose2d& planar) {
  const double dyaw = planar.yaw_rad - YawRad(T);
  Transform3d out = T;
  out.linear() = Eigen::AngleAxisd(dyaw, Eigen::Vector3d::UnitZ()).toRotationMatrix() * T.linear();
  out.translation().x() = planar.x_m;
  out.translation().y() = planar.y_m;
  return out;
}

}  // namespace

StatusOr<FramePose> PoseTracker::Resolve(const IngestFrame& frame) {
  FramePose pose;
  if (frame.T_map_sensor) {
    pose.T_map_sensor = *frame.T_map_sensor;
    pose.T_map_base = pose.T_map_sensor * frame.T_base_sensor.inverse();
    pose.source = PoseSource::kProvided;
    T_map_odom_ = pose.T_map_base * frame.T_odom_base.inverse();
    had_map_pose_ = true;
    localizer_.reset();  // a later frame without a pose starts again from this one
    last_T_odom_base_.reset();
  } else {
    pose.T_map_base = T_map_odom_ * frame.T_odom_base;
    pose.source = PoseSource::kOdometry;
    if (localizes()) {
      StatusOr<FramePose> localized = Localize(frame, pose.T_map_base);
      if (!localized.ok()) return localized.status();
      pose = *localized;
      // Odometry continues from the localized pose.
      T_map_odom_ = pose.T_map_base * frame.T_odom_base.inverse();
    }
    pose.T_map_sensor = pose.T_map_base * frame.T_base_sensor;
  }
  last_ = pose;
  return pose;
}

StatusOr<FramePose> PoseTracker::Localize(const IngestFrame& frame, const Transform3d& T_map_base_odometry) {
  if (localizer_ == nullptr) {
    auto created = localization::MakeLocalizer(localization::LocalizerMethod::kRoadClassification, roads_.field,
                                               roads_.filter);
    if (!created.ok()) return created.status();
    localizer_ = std::move(*created);
    localization::LocalizerInit init;
    init.seed = frame.seq;
    if (had_map_pose_) {
      init.mode = localization::InitMode::kTracking;
      init.pose = {T_map_base_odometry.translation().x(), T_map_base_odometry.translation().y(),
                   YawRad(T_map_base_odometry)};
      init.sigma_xy_m = roads_.handover_sigma_xy_m;
      init.sigma_yaw_rad = roads_.handover_sigma_yaw_rad;
    } else if (frame.gnss && roads_.projection) {
      init.mode = localization::InitMode::kGlobal;  // a fix has no heading
      const Eigen::Vector2d fix_map = roads_.projection->ToMap2d(frame.gnss->lat_deg, frame.gnss->lon_deg);
      init.pose = {fix_map.x(), fix_map.y(), 0.0};
      init.radius_m = std::max(roads_.gnss_min_radius_m, 3.0 * frame.gnss->horizontal_stddev_m);
    } else {
      init.mode = localization::InitMode::kGlobal;  // around the map origin
    }
    MAPSERVER_RETURN_IF_ERROR(localizer_->Init(init));
  } else if (last_T_odom_base_) {
    MAPSERVER_RETURN_IF_ERROR(localizer_->Predict(PlanarDelta(*last_T_odom_base_, frame.T_odom_base)));
  }
  last_T_odom_base_ = frame.T_odom_base;
  auto grid = roads_.classifier->Classify(frame.points_sensor, frame.T_base_sensor, frame.timestamp_s);
  if (!grid.ok()) return grid.status();
  if (!grid->cells.empty()) MAPSERVER_RETURN_IF_ERROR(localizer_->Update(*grid));
  auto estimate = localizer_->Estimate();
  if (!estimate.ok()) return estimate.status();
  FramePose pose;
  pose.source = PoseSource::kLocalized;
  pose.T_map_base = WithPlanarPose(T_map_base_odometry, estimate->T_map_base);
  pose.covariance_x_y_yaw = estimate->covariance;
  pose.converged = estimate->converged;
  return pose;
}

StatusOr<std::unique_ptr<RobotPipeline>> RobotPipeline::Create(std::string robot_id,
                                                               const dynamics::DynamicsConfig& config,
                                                               RoadLocalization roads) {
  StatusOr<std::unique_ptr<dynamics::DynamicsEstimator>> estimator = dynamics::MakeDynamicsEstimator(config);
  if (!estimator.ok()) return estimator.status();
  return std::unique_ptr<RobotPipeline>(
      new RobotPipeline(std::move(robot_id), std::move(*estimator), std::move(roads)));
}

StatusOr<PreparedFrame> RobotPipeline::Prepare(const IngestFrame& frame) {
  PreparedFrame prepared;
  FrameResult& result = prepared.result;
  StatusOr<FramePose> pose = poses_.Resolve(frame);
  if (!pose.ok()) return pose.status();
  result.pose = *pose;
  dynamics::DynamicsFrame dyn{frame.points_sensor, result.pose.T_map_sensor, true, frame.timestamp_s};
  StatusOr<DynamicProbabilitiesPerPoint> probabilities = estimator_->Estimate(dyn);
  if (!probabilities.ok()) return probabilities.status();
  prepared.probabilities = std::move(*probabilities);
  result.dynamics_times = estimator_->last_stage_times();
  // The estimator saw an unconverged localized scan (its motion history) but the map does not.
  result.integrated = !(result.pose.source == PoseSource::kLocalized && !result.pose.converged);
  return prepared;
}

FrameResult CommitPreparedFrame(PreparedFrame prepared, const IngestFrame& frame, mapping::MultiClassMap& map,
                                int commit_threads) {
  FrameResult result = std::move(prepared.result);
  if (!result.integrated) return result;
  mapping::ScanInput input;
  input.points_sensor = frame.points_sensor;
  input.probabilities = prepared.probabilities;
  input.T_map_sensor = result.pose.T_map_sensor;
  result.integration = map.Integrate(input, commit_threads);
  return result;
}

StatusOr<FrameResult> RobotPipeline::Process(const IngestFrame& frame, mapping::MultiClassMap& map,
                                             int commit_threads) {
  StatusOr<PreparedFrame> prepared = Prepare(frame);
  if (!prepared.ok()) return prepared.status();
  return CommitPreparedFrame(std::move(*prepared), frame, map, commit_threads);
}

}  // namespace mapserver::pipeline
