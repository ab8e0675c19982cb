#include "server/api/localization_service.h"

#include <string>

#include "server/api/unimplemented.h"

namespace mapserver::api {
namespace {

std::string Method(const char* name) {
  return std::string(v1::LocalizationService::service_full_name()) + "/" + name;
}

}  // namespace

grpc::ServerUnaryReactor* LocalizationServiceImpl::GetPose(grpc::CallbackServerContext* context,
                                                           const v1::GetPoseRequest* /*request*/,
                                                           v1::PoseEstimate* /*response*/) {
  return FinishUnaryNotImplemented(context, Method("GetPose"));
}

grpc::ServerWriteReactor<v1::PoseEstimate>* LocalizationServiceImpl::StreamPoses(
    grpc::CallbackServerContext* /*context*/, const v1::StreamPosesRequest* /*request*/) {
  return FinishWriteNotImplemented<v1::PoseEstimate>(Method("StreamPoses"));
}

}  // namespace mapserver::api
