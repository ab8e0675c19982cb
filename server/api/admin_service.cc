#include "server/api/admin_service.h"

#include <string>

#include "server/api/grpc_status.h"
#include "server/api/raw_calls.h"
#include "server/core/mapping/keys.h"

namespace mapserver::api {
namespace {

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
  map.road_layer = request.road_layer();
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

Status AdminServiceImpl::Answer(const grpc::CallbackServerContext& context, const v1::CreateMapRequest& request,
                                v1::MapInfo* response) const {
  MAPSERVER_RETURN_IF_ERROR(CheckCall(auth_, context, Access::kAdmin));
  auto created = runtime_->CreateMap(FromProto(request));
  if (!created.ok()) return created.status();
  auto handle = runtime_->FindMap(created->map_id);
  if (!handle.ok()) return handle.status();  // deleted meanwhile
  *response = service::MapInfoOf(**handle);
  return Status::Ok();
}

Status AdminServiceImpl::Answer(const grpc::CallbackServerContext& context, const v1::ListMapsRequest& /*request*/,
                                v1::ListMapsResponse* response) const {
  StatusOr<Principal> caller = CallerOf(auth_, context, Access::kRead);
  if (!caller.ok()) return caller.status();
  for (const MapSettings& info : runtime_->ListMaps()) {
    if (!MayRead(auth_, *caller, info.map_id)) continue;  // a robot token sees its own map
    auto handle = runtime_->FindMap(info.map_id);
    if (handle.ok()) *response->add_maps() = service::MapInfoOf(**handle);
  }
  return Status::Ok();
}

Status AdminServiceImpl::Answer(const grpc::CallbackServerContext& context, const v1::DeleteMapRequest& request,
                                v1::DeleteMapResponse* /*response*/) const {
  MAPSERVER_RETURN_IF_ERROR(CheckCall(auth_, context, Access::kAdmin));
  return runtime_->DeleteMap(request.map_id());
}

Status AdminServiceImpl::Answer(const grpc::CallbackServerContext& context, const v1::RegisterRobotRequest& request,
                                v1::RegisterRobotResponse* response) const {
  MAPSERVER_RETURN_IF_ERROR(CheckCall(auth_, context, Access::kAdmin));
  MAPSERVER_RETURN_IF_ERROR(ValidateEntityId("robot_id", request.robot_id()));
  MAPSERVER_RETURN_IF_ERROR(ValidateEntityId("map_id", request.map_id()));
  auto role = RoleFromProto(request.role());
  if (!role.ok()) return role.status();
  auto robot = runtime_->RegisterRobot(request.robot_id(), request.map_id(), *role);
  if (!robot.ok()) return robot.status();
  response->set_token(robot->token);
  return Status::Ok();
}

Status AdminServiceImpl::Answer(const grpc::CallbackServerContext& context, const v1::RotateRobotTokenRequest& request,
                                v1::RegisterRobotResponse* response) const {
  MAPSERVER_RETURN_IF_ERROR(CheckCall(auth_, context, Access::kAdmin));
  auto robot = runtime_->RotateRobotToken(request.map_id(), request.robot_id());
  if (!robot.ok()) return robot.status();
  response->set_token(robot->token);
  return Status::Ok();
}

Status AdminServiceImpl::Answer(const grpc::CallbackServerContext& context, const v1::RevokeRobotRequest& request,
                                v1::RevokeRobotResponse* /*response*/) const {
  MAPSERVER_RETURN_IF_ERROR(CheckCall(auth_, context, Access::kAdmin));
  return runtime_->RevokeRobot(request.map_id(), request.robot_id());
}

Status AdminServiceImpl::Answer(const grpc::CallbackServerContext& context, const v1::ListRobotsRequest& request,
                                v1::ListRobotsResponse* response) const {
  StatusOr<Principal> caller = CallerOf(auth_, context, Access::kRead, request.map_id());
  if (!caller.ok()) return caller.status();
  auto robots = runtime_->ListRobots(request.map_id());
  if (!robots.ok()) return robots.status();
  // Without a map: only the robots of the maps the caller may read.
  std::erase_if(*robots, [&](const RobotStatus& r) { return !MayRead(auth_, *caller, r.registration.map_id); });
  for (const RobotStatus& robot : *robots) {
    v1::RobotInfo* out = response->add_robots();
    out->set_robot_id(robot.registration.robot_id);
    out->set_map_id(robot.registration.map_id);
    out->set_role(ToProto(robot.registration.role));
    out->set_last_durable_seq(robot.last_durable_seq);
    out->set_connected(robot.connected);
    if (hub_ != nullptr) SourceRunsToProto(hub_->ProbabilitiesSources(robot.registration.map_id, robot.registration.robot_id), out);
  }
  return Status::Ok();
}

grpc::ServerUnaryReactor* AdminServiceImpl::CreateMap(grpc::CallbackServerContext* context,
                                                  const grpc::ByteBuffer* request, grpc::ByteBuffer* response) {
  return AnswerUnaryCall<v1::CreateMapRequest, v1::MapInfo>(
      context, request, response, [&](const v1::CreateMapRequest& r, v1::MapInfo* out) { return Answer(*context, r, out); });
}

grpc::ServerUnaryReactor* AdminServiceImpl::ListMaps(grpc::CallbackServerContext* context,
                                                  const grpc::ByteBuffer* request, grpc::ByteBuffer* response) {
  return AnswerUnaryCall<v1::ListMapsRequest, v1::ListMapsResponse>(
      context, request, response, [&](const v1::ListMapsRequest& r, v1::ListMapsResponse* out) { return Answer(*context, r, out); });
}

grpc::ServerUnaryReactor* AdminServiceImpl::DeleteMap(grpc::CallbackServerContext* context,
                                                  const grpc::ByteBuffer* request, grpc::ByteBuffer* response) {
  return AnswerUnaryCall<v1::DeleteMapRequest, v1::DeleteMapResponse>(
      context, request, response, [&](const v1::DeleteMapRequest& r, v1::DeleteMapResponse* out) { return Answer(*context, r, out); });
}

grpc::ServerUnaryReactor* AdminServiceImpl::RegisterRobot(grpc::CallbackServerContext* context,
                                                  const grpc::ByteBuffer* request, grpc::ByteBuffer* response) {
  return AnswerUnaryCall<v1::RegisterRobotRequest, v1::RegisterRobotResponse>(
      context, request, response, [&](const v1::RegisterRobotRequest& r, v1::RegisterRobotResponse* out) { return Answer(*context, r, out); });
}

grpc::ServerUnaryReactor* AdminServiceImpl::RotateRobotToken(grpc::CallbackServerContext* context,
                                                  const grpc::ByteBuffer* request, grpc::ByteBuffer* response) {
  return AnswerUnaryCall<v1::RotateRobotTokenRequest, v1::RegisterRobotResponse>(
      context, request, response, [&](const v1::RotateRobotTokenRequest& r, v1::RegisterRobotResponse* out) { return Answer(*context, r, out); });
}

grpc::ServerUnaryReactor* AdminServiceImpl::RevokeRobot(grpc::CallbackServerContext* context,
                                                  const grpc::ByteBuffer* request, grpc::ByteBuffer* response) {
  return AnswerUnaryCall<v1::RevokeRobotRequest, v1::RevokeRobotResponse>(
      context, request, response, [&](const v1::RevokeRobotRequest& r, v1::RevokeRobotResponse* out) { return Answer(*context, r, out); });
}

grpc::ServerUnaryReactor* AdminServiceImpl::ListRobots(grpc::CallbackServerContext* context,
                                                  const grpc::ByteBuffer* request, grpc::ByteBuffer* response) {
  return AnswerUnaryCall<v1::ListRobotsRequest, v1::ListRobotsResponse>(
      context, request, response, [&](const v1::ListRobotsRequest& r, v1::ListRobotsResponse* out) { return Answer(*context, r, out); });
}

}  // namespace mapserver::api
