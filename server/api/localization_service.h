// gRPC service mapserver.v1.LocalizationService (robot poses in the map frame).
// The first draft answers every method with UNIMPLEMENTED; later issues fill them in here,
// converting between proto and core types at this edge.
// Thread-safety: the service object is shared by all calls and has no mutable state.
#pragma once

#include "mapserver/v1/localization.grpc.pb.h"

namespace mapserver::api {

namespace v1 = ::mapserver::v1;

class LocalizationServiceImpl final : public v1::LocalizationService::CallbackService {
 public:
  grpc::ServerUnaryReactor* GetPose(grpc::CallbackServerContext* context,
                                    const v1::GetPoseRequest* request,
                                    v1::PoseEstimate* response) override;
  grpc::ServerWriteReactor<v1::PoseEstimate>* StreamPoses(
      grpc::CallbackServerContext* context, const v1::StreamPosesRequest* request) override;
};

}  // namespace mapserver::api
