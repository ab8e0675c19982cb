// gRPC service mapserver.v1.AdminService: maps and robot registrations, on the MapRuntime.
// Converts between proto and runtime types at this edge; validation messages name the request
// fields (the runtime's own messages already do).
// Thread-safety: the service object is shared by all calls; the runtime synchronises.
#pragma once

#include "mapserver/v1/admin.grpc.pb.h"
#include "server/api/auth.h"
#include "server/ingest_hub.h"
#include "server/map_runtime.h"
#include "server/service/map_queries.h"

namespace mapserver::api {

namespace v1 = ::mapserver::v1;

// Every method raw: the service parses its requests (raw_calls.h).
using AdminServiceBase = v1::AdminService::WithRawCallbackMethod_CreateMap<v1::AdminService::WithRawCallbackMethod_ListMaps<v1::AdminService::WithRawCallbackMethod_DeleteMap<v1::AdminService::WithRawCallbackMethod_RegisterRobot<v1::AdminService::WithRawCallbackMethod_RotateRobotToken<v1::AdminService::WithRawCallbackMethod_RevokeRobot<v1::AdminService::WithRawCallbackMethod_ListRobots<v1::AdminService::Service>>>>>>>;

class AdminServiceImpl final : public AdminServiceBase {
 public:
  // `runtime`, `auth` (null: every call allowed) and `hub` (null: no probabilities sources in
  // ListRobots) must outlive the service.
  explicit AdminServiceImpl(MapRuntime* runtime, const Authenticator* auth = nullptr, const IngestHub* hub = nullptr)
      : runtime_(runtime), auth_(auth), hub_(hub) {}

  using AdminServiceBase::CreateMap;
  using AdminServiceBase::ListMaps;
  using AdminServiceBase::DeleteMap;
  using AdminServiceBase::RegisterRobot;
  using AdminServiceBase::RotateRobotToken;
  using AdminServiceBase::RevokeRobot;
  using AdminServiceBase::ListRobots;
  grpc::ServerUnaryReactor* CreateMap(grpc::CallbackServerContext* context, const grpc::ByteBuffer* request,
                                 grpc::ByteBuffer* response) override;
  grpc::ServerUnaryReactor* ListMaps(grpc::CallbackServerContext* context, const grpc::ByteBuffer* request,
                                 grpc::ByteBuffer* response) override;
  grpc::ServerUnaryReactor* DeleteMap(grpc::CallbackServerContext* context, const grpc::ByteBuffer* request,
                                 grpc::ByteBuffer* response) override;
  grpc::ServerUnaryReactor* RegisterRobot(grpc::CallbackServerContext* context, const grpc::ByteBuffer* request,
                                 grpc::ByteBuffer* response) override;
  grpc::ServerUnaryReactor* RotateRobotToken(grpc::CallbackServerContext* context, const grpc::ByteBuffer* request,
                                 grpc::ByteBuffer* response) override;
  grpc::ServerUnaryReactor* RevokeRobot(grpc::CallbackServerContext* context, const grpc::ByteBuffer* request,
                                 grpc::ByteBuffer* response) override;
  grpc::ServerUnaryReactor* ListRobots(grpc::CallbackServerContext* context, const grpc::ByteBuffer* request,
                                 grpc::ByteBuffer* response) override;

 private:
  Status Answer(const grpc::CallbackServerContext& context, const v1::CreateMapRequest& request,
                v1::MapInfo* response) const;
  Status Answer(const grpc::CallbackServerContext& context, const v1::ListMapsRequest& request,
                v1::ListMapsResponse* response) const;
  Status Answer(const grpc::CallbackServerContext& context, const v1::DeleteMapRequest& request,
                v1::DeleteMapResponse* response) const;
  Status Answer(const grpc::CallbackServerContext& context, const v1::RegisterRobotRequest& request,
                v1::RegisterRobotResponse* response) const;
  Status Answer(const grpc::CallbackServerContext& context, const v1::RotateRobotTokenRequest& request,
                v1::RegisterRobotResponse* response) const;
  Status Answer(const grpc::CallbackServerContext& context, const v1::RevokeRobotRequest& request,
                v1::RevokeRobotResponse* response) const;
  Status Answer(const grpc::CallbackServerContext& context, const v1::ListRobotsRequest& request,
                v1::ListRobotsResponse* response) const;

  MapRuntime* const runtime_;
  const Authenticator* const auth_;
  const IngestHub* const hub_;
};

}  // namespace mapserver::api
