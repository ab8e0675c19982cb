// gRPC service mapserver.v1.LocalizationService (robot poses in the map frame).
// GetPose answers the latest pose of a robot (or the latest at or before a time) from the ingest
// pipeline; StreamPoses sends the latest pose of each followed robot that has one, then every
// new pose as its frame is integrated, until the client cancels or the server shuts down.
// Thread-safety: the service object is shared by all calls and has no mutable state.
#pragma once

#include "mapserver/v1/localization.grpc.pb.h"
#include "server/api/auth.h"
#include "server/ingest_hub.h"

namespace mapserver::api {

namespace v1 = ::mapserver::v1;

// Every method raw: the service parses its requests (raw_calls.h).
using LocalizationServiceBase = v1::LocalizationService::WithRawCallbackMethod_GetPose<
    v1::LocalizationService::WithRawCallbackMethod_StreamPoses<v1::LocalizationService::Service>>;

class LocalizationServiceImpl final : public LocalizationServiceBase {
 public:
  // `runtime`, `hub` and `auth` (null: every call allowed) must outlive the service.
  LocalizationServiceImpl(const MapRuntime* runtime, IngestHub* hub, const Authenticator* auth = nullptr)
      : runtime_(runtime), hub_(hub), auth_(auth) {}
  using LocalizationServiceBase::GetPose;
  using LocalizationServiceBase::StreamPoses;
  grpc::ServerUnaryReactor* GetPose(grpc::CallbackServerContext* context, const grpc::ByteBuffer* request,
                                    grpc::ByteBuffer* response) override;
  grpc::ServerWriteReactor<grpc::ByteBuffer>* StreamPoses(grpc::CallbackServerContext* context,
                                                          const grpc::ByteBuffer* request) override;

 private:
  Status Answer(const grpc::CallbackServerContext& context, const v1::GetPoseRequest& request,
                v1::PoseEstimate* response) const;

  const MapRuntime* runtime_;
  IngestHub* hub_;
  const Authenticator* auth_;
};

}  // namespace mapserver::api
