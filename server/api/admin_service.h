// gRPC service mapserver.v1.AdminService (administration of maps and robot registrations).
// The first draft answers every method with UNIMPLEMENTED; later issues fill them in here,
// converting between proto and core types at this edge.
// Thread-safety: the service object is shared by all calls and has no mutable state.
#pragma once

#include "mapserver/v1/admin.grpc.pb.h"

namespace mapserver::api {

namespace v1 = ::mapserver::v1;

class AdminServiceImpl final : public v1::AdminService::CallbackService {
 public:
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
};

}  // namespace mapserver::api
