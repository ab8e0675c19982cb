#include "server/api/localization_service.h"

#include <chrono>
#include <cmath>
#include <functional>
#include <memory>
#include <set>
#include <string>
#include <vector>

#include "server/api/grpc_status.h"
#include "server/api/write_reactor.h"
#include "server/service/pose_feed.h"

namespace mapserver::api {
namespace {

// How often an idle pose stream checks for cancellation and shutdown [ms].
constexpr int kPosePollMs = 100;
}  // namespace

Status LocalizationServiceImpl::Answer(const grpc::CallbackServerContext& context, const v1::GetPoseRequest& request,
                                       v1::PoseEstimate* response) const {
  StatusOr<Principal> caller = CallerOf(auth_, context, Access::kRead);
  if (!caller.ok()) return caller.status();
  if (Status valid = ValidateEntityId("robot_id", request.robot_id()); !valid.ok()) return valid;
  std::optional<double> at;
  if (request.has_timestamp_s()) {
    if (!std::isfinite(request.timestamp_s())) return InvalidArgumentError("timestamp_s: not a finite number");
    at = request.timestamp_s();
  }
  StatusOr<RobotPose> pose = hub_->GetPose(request.robot_id(), at);
  if (!pose.ok()) return pose.status();
  if (!MayRead(auth_, *caller, pose->map_id)) {
    return Status(StatusCode::kPermissionDenied, "authorization: " + caller->Describe() +
                                                     " may not read the pose of robot \"" + request.robot_id() +
                                                     "\" of another map");
  }
  *response = PoseToProto(*pose);
  return Status::Ok();
}

grpc::ServerUnaryReactor* LocalizationServiceImpl::GetPose(grpc::CallbackServerContext* context,
                                                           const grpc::ByteBuffer* request, grpc::ByteBuffer* response) {
  return AnswerUnaryCall<v1::GetPoseRequest, v1::PoseEstimate>(
      context, request, response,
      [&](const v1::GetPoseRequest& r, v1::PoseEstimate* out) { return Answer(*context, r, out); });
}

grpc::ServerWriteReactor<grpc::ByteBuffer>* LocalizationServiceImpl::StreamPoses(
    grpc::CallbackServerContext* context, const grpc::ByteBuffer* request_bytes) {
  auto parsed = ParseStreamRequest<v1::StreamPosesRequest>(request_bytes);
  if (!parsed.ok()) return FinishedWriter(parsed.status());
  const v1::StreamPosesRequest* request = &*parsed;
  StatusOr<Principal> caller = CallerOf(auth_, *context, Access::kRead);
  if (!caller.ok()) return FinishedWriter(caller.status());
  // A robot token follows only the robots of maps it may read.
  const Authenticator* auth = auth_;
  const std::function<bool(const std::string&)> readable = [auth, who = *caller](const std::string& map_id) {
    return MayRead(auth, who, map_id);
  };
  std::set<std::string> robots;
  for (int i = 0; i < request->robot_ids_size(); ++i) {
    const std::string& id = request->robot_ids(i);
    if (Status valid = ValidateEntityId("robot_ids[" + std::to_string(i) + "]", id); !valid.ok()) {
      return FinishedWriter(valid);
    }
    robots.insert(id);
  }
  // The robots whose latest pose opens the stream: the named ones, else every registered one.
  std::set<std::string> initial = robots;
  if (initial.empty()) {
    if (auto all = runtime_->ListRobots(""); all.ok()) {
      for (const RobotStatus& robot : *all) {
        if (readable(robot.registration.map_id)) initial.insert(robot.registration.robot_id);
      }
    }
  }
  // Listening starts now, before the latest poses are read (service::PoseFeed).
  auto feed = std::make_shared<service::PoseFeed>(
      *hub_, *runtime_,
      [robots = std::move(robots), readable](const RobotPose& pose) {
        return (robots.empty() || robots.count(pose.robot_id) > 0) && readable(pose.map_id);
      },
      std::vector<std::string>(initial.begin(), initial.end()));
  return new WorkerWriteReactor<v1::PoseEstimate>([feed](WorkerWriteReactor<v1::PoseEstimate>& writer) -> Status {
    while (!writer.cancelled() && feed->Ended().ok()) {
      for (const RobotPose& pose : feed->TakePoses()) {
        if (!writer.Write(PoseToProto(pose))) return Status::Ok();
      }
      feed->WaitForPose(std::chrono::milliseconds(kPosePollMs));
    }
    return Status::Ok();
  });
}

}  // namespace mapserver::api
