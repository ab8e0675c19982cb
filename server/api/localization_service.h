// gRPC service mapserver.v1.LocalizationService (robot poses in the map frame).
// GetPose answers the latest pose of a robot (or the latest at or before a time) from the ingest
// pipeline; StreamPoses is not implemented yet (UNIMPLEMENTED).
// Thread-safety: the service object is shared by all calls and has no mutable state.
#pragma once

#include "mapserver/v1/localization.grpc.pb.h"
#include "server/ingest_hub.h"

namespace mapserver::api {

namespace v1 = ::mapserver::v1;

class LocalizationServiceImpl final : public v1::LocalizationService::CallbackService {
 public:
  explicit LocalizationServiceImpl(const IngestHub* hub) : hub_(hub) {}
  grpc::ServerUnaryReactor* GetPose(grpc::CallbackServerContext* context,
                                    const v1::GetPoseRequest* request,
                                    v1::PoseEstimate* response) override;
  grpc::ServerWriteReactor<v1::PoseEstimate>* StreamPoses(
      grpc::CallbackServerContext* context, const v1::StreamPosesRequest* request) override;

 private:
  const IngestHub* hub_;
};

}  // namespace mapserver::api
