#include "server/api/admin_service.h"

#include <string>

#include "server/api/grpc_status.h"
#include "server/core/mapping/keys.h"

namespace mapserver::api {
namespace {

grpc::ServerUnaryReactor* FinishUnary(grpc::CallbackServerContext* context, const Status& status) {
  grpc::ServerUnaryReactor* reactor = context->DefaultReactor();
  reactor->Finish(ToGrpcStatus(status));
  return reactor;
}

NewMap FromProto(const v1::CreateMapRequest& request) {
  NewMap map;
  map.map_id = request.map_id();
  if (request.has_origin()) {
    map.origin = GeodeticOrigin{request.origin().lat_deg(), request.origin().lon_deg(), request.origin().alt_m()};
  }
  map.voxel_size_m = request.voxel_size_m();
  map.max_range_m = request.max_range_m();
  map.osm_path = request.osm_path();
  map.ray_tracing = request.ray_tracing();
  return map;
}

StatusOr<RegisteredRobotRole> RoleFromProto(v1::RobotRole role) {
  switch (role) {
    case v1::ROBOT_ROLE_MAPPER:
      return RegisteredRobotRole::kMapper;
    case v1::ROBOT_ROLE_LOCALIZE_ONLY:
      return RegisteredRobotRole::kLocalizeOnly;
    case v1::ROBOT_ROLE_VIEWER:
      return RegisteredRobotRole::kViewer;
    default:
      break;
  }
  return InvalidArgumentError("role: required, one of ROBOT_ROLE_MAPPER, "
                              "ROBOT_ROLE_LOCALIZE_ONLY, ROBOT_ROLE_VIEWER (got " +
                              std::to_string(static_cast<int>(role)) + ")");
}

v1::RobotRole ToProto(RegisteredRobotRole role) {
  switch (role) {
    case RegisteredRobotRole::kMapper:
      return v1::ROBOT_ROLE_MAPPER;
    case RegisteredRobotRole::kLocalizeOnly:
      return v1::ROBOT_ROLE_LOCALIZE_ONLY;
    case RegisteredRobotRole::kViewer:
      return v1::ROBOT_ROLE_VIEWER;
  }
  return v1::ROBOT_ROLE_UNSPECIFIED;
}

}  // namespace

void ToProto(const MapHandle& map, v1::MapInfo* out) {
  const MapSettings& info = map.info();
  out->set_map_id(info.map_id);
  if (const std::optional<GeodeticOrigin> origin = map.origin()) {
    out->mutable_origin()->set_lat_deg(origin->lat_deg);
    out->mutable_origin()->set_lon_deg(origin->lon_deg);
    out->mutable_origin()->set_alt_m(origin->alt_m);
  }
  out->set_voxel_size_m(info.voxel_size_m);
  out->set_max_range_m(info.max_range_m);
  out->set_block_size_cells(static_cast<uint32_t>(mapping::kBlockSide));
  out->set_has_road_network(map.roads() != nullptr);
  out->set_map_version(map.map().version());
  out->set_created_timestamp_s(info.created_timestamp_s);
  out->set_ray_tracing(mapping::RayTracingName(info.ray_tracing));
}

grpc::ServerUnaryReactor* AdminServiceImpl::CreateMap(grpc::CallbackServerContext* context,
                                                      const v1::CreateMapRequest* request,
                                                      v1::MapInfo* response) {
  if (Status allowed = CheckCall(auth_, *context, Access::kAdmin); !allowed.ok()) return FinishUnary(context, allowed);
  auto created = runtime_->CreateMap(FromProto(*request));
  if (!created.ok()) return FinishUnary(context, created.status());
  auto handle = runtime_->FindMap(created->map_id);
  if (!handle.ok()) return FinishUnary(context, handle.status());  // deleted meanwhile
  ToProto(**handle, response);
  return FinishUnary(context, Status::Ok());
}

grpc::ServerUnaryReactor* AdminServiceImpl::ListMaps(grpc::CallbackServerContext* context,
                                                     const v1::ListMapsRequest* /*request*/,
                                                     v1::ListMapsResponse* response) {
  if (Status allowed = CheckCall(auth_, *context, Access::kRead); !allowed.ok()) return FinishUnary(context, allowed);
  for (const MapSettings& info : runtime_->ListMaps()) {
    auto handle = runtime_->FindMap(info.map_id);
    if (handle.ok()) ToProto(**handle, response->add_maps());
  }
  return FinishUnary(context, Status::Ok());
}

grpc::ServerUnaryReactor* AdminServiceImpl::DeleteMap(grpc::CallbackServerContext* context,
                                                      const v1::DeleteMapRequest* request,
                                                      v1::DeleteMapResponse* /*response*/) {
  if (Status allowed = CheckCall(auth_, *context, Access::kAdmin); !allowed.ok()) return FinishUnary(context, allowed);
  return FinishUnary(context, runtime_->DeleteMap(request->map_id()));
}

grpc::ServerUnaryReactor* AdminServiceImpl::RegisterRobot(
    grpc::CallbackServerContext* context, const v1::RegisterRobotRequest* request,
    v1::RegisterRobotResponse* response) {
  if (Status allowed = CheckCall(auth_, *context, Access::kAdmin); !allowed.ok()) return FinishUnary(context, allowed);
  if (Status id = ValidateEntityId("robot_id", request->robot_id()); !id.ok()) {
    return FinishUnary(context, id);
  }
  if (Status id = ValidateEntityId("map_id", request->map_id()); !id.ok()) {
    return FinishUnary(context, id);
  }
  auto role = RoleFromProto(request->role());
  if (!role.ok()) return FinishUnary(context, role.status());
  auto robot = runtime_->RegisterRobot(request->robot_id(), request->map_id(), *role);
  if (!robot.ok()) return FinishUnary(context, robot.status());
  response->set_token(robot->token);
  return FinishUnary(context, Status::Ok());
}

grpc::ServerUnaryReactor* AdminServiceImpl::ListRobots(grpc::CallbackServerContext* context,
                                                       const v1::ListRobotsRequest* request,
                                                       v1::ListRobotsResponse* response) {
  if (Status allowed = CheckCall(auth_, *context, Access::kRead); !allowed.ok()) return FinishUnary(context, allowed);
  auto robots = runtime_->ListRobots(request->map_id());
  if (!robots.ok()) return FinishUnary(context, robots.status());
  for (const RobotStatus& robot : *robots) {
    v1::RobotInfo* out = response->add_robots();
    out->set_robot_id(robot.registration.robot_id);
    out->set_map_id(robot.registration.map_id);
    out->set_role(ToProto(robot.registration.role));
    out->set_last_durable_seq(robot.last_durable_seq);
    out->set_connected(robot.connected);
  }
  return FinishUnary(context, Status::Ok());
}

}  // namespace mapserver::api
