#include "server/api/localization_service.h"

#include <string>

#include "server/api/grpc_status.h"
#include "server/api/unimplemented.h"

namespace mapserver::api {
namespace {

std::string Method(const char* name) {
  return std::string(v1::LocalizationService::service_full_name()) + "/" + name;
}

}  // namespace

grpc::ServerUnaryReactor* LocalizationServiceImpl::GetPose(grpc::CallbackServerContext* context,
                                                           const v1::GetPoseRequest* request,
                                                           v1::PoseEstimate* response) {
  grpc::ServerUnaryReactor* reactor = context->DefaultReactor();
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
    grpc::CallbackServerContext* /*context*/, const v1::StreamPosesRequest* /*request*/) {
  return FinishWriteNotImplemented<v1::PoseEstimate>(Method("StreamPoses"));
}

}  // namespace mapserver::api
