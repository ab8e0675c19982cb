#include "edge/robot_estimator.h"

#include <memory>
#include <utility>

#include "server/core/dynamics/estimators.h"

namespace mapserver::edge {

StatusOr<std::function<Status(client::IngestFrame& frame)>> MakeRobotEstimator(const RobotEstimatorOptions& options) {
  dynamics::DynamicsConfig config;
  config.estimator = options.estimator;
  if (!options.model_dir.empty()) config.model_dir = options.model_dir;
  config.image = options.image;
  auto made = dynamics::MakeDynamicsEstimator(config);
  if (!made.ok()) return made.status();
  std::shared_ptr<dynamics::DynamicsEstimator> estimator(std::move(*made));
  const std::string source = estimator->Name() + " on the robot";
  return std::function<Status(client::IngestFrame&)>([estimator, source](client::IngestFrame& frame) -> Status {
    const Transform3d T_map_sensor = frame.T_map_sensor.value_or(Transform3d::Identity());
    dynamics::DynamicsFrame input{frame.scan.points_sensor, T_map_sensor, frame.T_map_sensor.has_value(),
                                  frame.scan.timestamp_s, frame.scan.has_ring() ? std::span<const uint16_t>(frame.scan.ring)
                                                                                : std::span<const uint16_t>()};
    StatusOr<DynamicProbabilitiesPerPoint> probabilities = estimator->Estimate(input);
    if (!probabilities.ok()) return probabilities.status();
    frame.probabilities = std::move(*probabilities);
    frame.probabilities_source = source;
    return Status::Ok();
  });
}

}  // namespace mapserver::edge
