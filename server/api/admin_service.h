// gRPC service mapserver.v1.AdminService: maps and robot registrations, on the MapRuntime.
// Converts between proto and runtime types at this edge; validation messages name the request
// fields (the runtime's own messages already do).
// Thread-safety: the service object is shared by all calls; the runtime synchronises.
#pragma once

#include "mapserver/v1/admin.grpc.pb.h"
#include "server/api/auth.h"
#include "server/map_runtime.h"

namespace mapserver::api {

namespace v1 = ::mapserver::v1;

// The proto form of a map's settings and state (map_version read now).
void ToProto(const MapHandle& map, v1::MapInfo* out);

class AdminServiceImpl final : public v1::AdminService::CallbackService {
 public:
  // `runtime` must outlive the service.
  // `runtime` and `auth` (null: every call allowed) must outlive the service.
  explicit AdminServiceImpl(MapRuntime* runtime, const Authenticator* auth = nullptr)
      : runtime_(runtime), auth_(auth) {}

  grpc::ServerUnaryReactor* CreateMap(grpc::CallbackServerContext* context,
                                      const v1::CreateMapRequest* request,
                                      v1::MapInfo* response) override;
  grpc::ServerUnaryReactor* ListMaps(grpc::CallbackServerContext* context,
                                     const v1::ListMapsRequest* request,
                                     v1::ListMapsResponse* response) override;
  grpc::ServerUnaryReactor* DeleteMap(grpc::CallbackServerContext* context,
                                      const v1::DeleteMapRequest* request,
                                      v1::DeleteMapResponse* response) override;
  grpc::ServerUnaryReactor* RegisterRobot(grpc::CallbackServerContext* context,
                                          const v1::RegisterRobotRequest* request,
                                          v1::RegisterRobotResponse* response) override;
  grpc::ServerUnaryReactor* ListRobots(grpc::CallbackServerContext* context,
                                       const v1::ListRobotsRequest* request,
                                       v1::ListRobotsResponse* response) override;

 private:
  MapRuntime* const runtime_;
  const Authenticator* const auth_;
};

}  // namespace mapserver::api
