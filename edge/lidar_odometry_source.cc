#include "edge/lidar_odometry_source.h"

#include <utility>
#include <vector>

#include "server/core/registration/lidar_odometry.h"

namespace mapserver::edge {
namespace {

using client::EnuMapFrame;
using client::Geodetic;
using client::ReplayFrame;
using client::ReplayPoseFrame;
using client::ReplaySource;

class LidarOdometrySource : public ReplaySource {
 public:
  explicit LidarOdometrySource(std::unique_ptr<ReplaySource> inner) : inner_(std::move(inner)) {}

  size_t size() const override { return inner_->size(); }
  ReplayPoseFrame pose_frame() const override { return inner_->pose_frame(); }
  std::optional<Geodetic> FixOf(size_t index) const override { return inner_->FixOf(index); }

  StatusOr<ReplayFrame> ReadInMap(size_t index, const EnuMapFrame* map_frame) const override {
    // Register the frames before `index` that are not yet.
    while (T_odom_sensor_.size() < index) {
      StatusOr<ReplayFrame> earlier = inner_->ReadInMap(T_odom_sensor_.size(), map_frame);
      if (!earlier.ok()) return earlier.status();
      MAPSERVER_RETURN_IF_ERROR(Register(*earlier));
    }
    StatusOr<ReplayFrame> frame = inner_->ReadInMap(index, map_frame);
    if (!frame.ok()) return frame.status();
    if (T_odom_sensor_.size() == index) MAPSERVER_RETURN_IF_ERROR(Register(*frame));
    const Transform3d& T_base_sensor = frame->T_base_sensor;
    frame->T_odom_base = T_base_sensor * T_odom_sensor_[index] * T_base_sensor.inverse();
    return frame;
  }

  std::string Describe() const override {
    return inner_->Describe() + "; odometry from the scans (LiDAR odometry, scan-to-local-map ICP)";
  }

 private:
  Status Register(const ReplayFrame& frame) const {
    StatusOr<registration::LidarOdometryStep> step = odometry_.Add(frame.scan.points_sensor);
    if (!step.ok()) {
      return FailedPreconditionError("frame " + std::to_string(T_odom_sensor_.size()) +
                                     ": LiDAR odometry: " + step.status().message());
    }
    T_odom_sensor_.push_back(step->T_odom_sensor);
    return Status::Ok();
  }

  std::unique_ptr<ReplaySource> inner_;
  // Reads register frames as they go (the source's interface is const).
  mutable registration::LidarOdometry odometry_;
  mutable std::vector<Transform3d> T_odom_sensor_;
};

}  // namespace

std::unique_ptr<ReplaySource> WithLidarOdometry(std::unique_ptr<ReplaySource> source) {
  return std::make_unique<LidarOdometrySource>(std::move(source));
}

}  // namespace mapserver::edge
