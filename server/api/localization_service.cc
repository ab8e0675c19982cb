#include "server/api/localization_service.h"

#include <chrono>
#include <condition_variable>
#include <deque>
#include <mutex>
#include <set>
#include <string>

#include "server/api/grpc_status.h"
#include "server/api/write_reactor.h"

namespace mapserver::api {
namespace {

// How often an idle pose stream checks for cancellation and shutdown [ms].
constexpr int kPosePollMs = 100;
}  // namespace

grpc::ServerUnaryReactor* LocalizationServiceImpl::GetPose(grpc::CallbackServerContext* context,
                                                           const v1::GetPoseRequest* request,
                                                           v1::PoseEstimate* response) {
  grpc::ServerUnaryReactor* reactor = context->DefaultReactor();
  if (Status allowed = CheckCall(auth_, *context, Access::kRead); !allowed.ok()) {
    reactor->Finish(ToGrpcStatus(allowed));
    return reactor;
  }
  if (request->robot_id().empty()) {
    reactor->Finish(ToGrpcStatus(InvalidArgumentError("robot_id: required")));
    return reactor;
  }
  std::optional<double> at;
  if (request->has_timestamp_s()) at = request->timestamp_s();
  StatusOr<RobotPose> pose = hub_->GetPose(request->robot_id(), at);
  if (!pose.ok()) {
    reactor->Finish(ToGrpcStatus(pose.status()));
    return reactor;
  }
  *response = PoseToProto(*pose);
  reactor->Finish(grpc::Status::OK);
  return reactor;
}

grpc::ServerWriteReactor<v1::PoseEstimate>* LocalizationServiceImpl::StreamPoses(
    grpc::CallbackServerContext* context, const v1::StreamPosesRequest* request) {
  if (Status allowed = CheckCall(auth_, *context, Access::kRead); !allowed.ok()) {
    return FinishedWriter<v1::PoseEstimate>(allowed);
  }
  std::set<std::string> robots;
  for (int i = 0; i < request->robot_ids_size(); ++i) {
    const std::string& id = request->robot_ids(i);
    if (Status valid = ValidateEntityId("robot_ids[" + std::to_string(i) + "]", id); !valid.ok()) {
      return FinishedWriter<v1::PoseEstimate>(valid);
    }
    robots.insert(id);
  }
  // The robots whose latest pose opens the stream: the named ones, else every registered one.
  std::set<std::string> initial = robots;
  if (initial.empty()) {
    if (auto all = runtime_->ListRobots(""); all.ok()) {
      for (const RobotStatus& robot : *all) initial.insert(robot.registration.robot_id);
    }
  }
  IngestHub* hub = hub_;
  const MapRuntime* runtime = runtime_;
  return new WorkerWriteReactor<v1::PoseEstimate>(
      [hub, runtime, robots = std::move(robots), initial = std::move(initial)](
          WorkerWriteReactor<v1::PoseEstimate>& writer) -> Status {
        // Listening starts before the latest poses are read, so none falls in between (a pose
        // may come twice: once as latest and once live).
        PoseSubscription live(*hub, [robots](const RobotPose& pose) {
          return robots.empty() || robots.count(pose.robot_id) > 0;
        });
        Status result = Status::Ok();
        bool open = true;
        for (const std::string& id : initial) {
          StatusOr<RobotPose> latest = hub->GetPose(id, std::nullopt);
          if (latest.ok() && !writer.Write(PoseToProto(*latest))) {
            open = false;
            break;
          }
        }
        while (open && !writer.cancelled() && !runtime->shutting_down()) {
          for (const RobotPose& pose : live.Wait(std::chrono::milliseconds(kPosePollMs))) {
            if (!writer.Write(PoseToProto(pose))) {
              open = false;
              break;
            }
          }
        }
        return result;
      });
}

}  // namespace mapserver::api
