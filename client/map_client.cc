#include "client/map_client.h"

#include <grpcpp/client_context.h>
#include <grpcpp/create_channel.h>
#include <grpcpp/security/credentials.h>
#include <grpcpp/support/channel_arguments.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <utility>

#include "client/grpc_status.h"
#include "client/map_client_impl.h"

namespace mapserver::client {
namespace {

namespace health_v1 = ::grpc::health::v1;

// A year: longer timeouts are a mistake, and chrono arithmetic must not overflow.
constexpr double kMaxTimeoutS = 365.0 * 24.0 * 3600.0;

Geodetic FromProto(const v1::GeodeticPoint& point) {
  return {point.lat_deg(), point.lon_deg(), point.alt_m()};
}

void ToProto(const Geodetic& point, v1::GeodeticPoint* out) {
  out->set_lat_deg(point.lat_deg);
  out->set_lon_deg(point.lon_deg);
  out->set_alt_m(point.alt_m);
}

MapInfo FromProto(const v1::MapInfo& info) {
  MapInfo out;
  out.map_id = info.map_id();
  if (info.has_origin()) out.origin = FromProto(info.origin());
  out.voxel_size_m = info.voxel_size_m();
  out.max_range_m = info.max_range_m();
  out.block_size_cells = info.block_size_cells();
  out.has_road_network = info.has_road_network();
  out.map_version = info.map_version();
  out.created_timestamp_s = info.created_timestamp_s();
  out.ray_tracing = info.ray_tracing();
  out.road_layer = info.road_layer();
  return out;
}

RobotRole FromProto(v1::RobotRole role) {
  switch (role) {
    case v1::ROBOT_ROLE_MAPPER:
      return RobotRole::kMapper;
    case v1::ROBOT_ROLE_LOCALIZE_ONLY:
      return RobotRole::kLocalizeOnly;
    case v1::ROBOT_ROLE_VIEWER:
      return RobotRole::kViewer;
    default:
      return RobotRole::kUnspecified;
  }
}

Transform3d FromProto(const v1::Transform& transform) {
  const Eigen::Quaterniond q(transform.rotation().w(), transform.rotation().x(),
                             transform.rotation().y(), transform.rotation().z());
  Transform3d T = Transform3d::Identity();
  // A server pose is trusted to be a unit quaternion; an all-zero default stays identity.
  if (q.norm() > 0.0) T.linear() = q.normalized().toRotationMatrix();
  T.translation() = Eigen::Vector3d(transform.translation_m().x(), transform.translation_m().y(),
                                    transform.translation_m().z());
  return T;
}

Pose FromProto(const v1::PoseEstimate& estimate) {
  Pose pose;
  pose.robot_id = estimate.robot_id();
  pose.map_id = estimate.map_id();
  pose.timestamp_s = estimate.timestamp_s();
  pose.seq = estimate.seq();
  pose.T_map_base = FromProto(estimate.t_map_base());
  pose.T_map_sensor = FromProto(estimate.t_map_sensor());
  pose.covariance_x_y_yaw.assign(estimate.covariance_x_y_yaw().begin(),
                                 estimate.covariance_x_y_yaw().end());
  pose.source = static_cast<PoseSource>(
      estimate.source() >= 0 && estimate.source() <= 4 ? estimate.source() : 0);
  pose.base_geodetic = FromProto(estimate.base_geodetic());
  pose.converged = estimate.converged();
  return pose;
}

StatusOr<std::vector<PackedCell>> DecodeCells(const v1::PackedCells& cells) {
  return DecodePackedCells(cells.data(), cells.count());
}

bool IsFiniteBox(const BoxMap& box) {
  for (double v : {box.min_x_m, box.min_y_m, box.min_z_m, box.max_x_m, box.max_y_m, box.max_z_m}) {
    if (!std::isfinite(v)) return false;
  }
  return true;
}

}  // namespace

Pose PoseFromProto(const v1::PoseEstimate& estimate) { return FromProto(estimate); }

std::string_view HealthStateName(HealthState state) {
  switch (state) {
    case HealthState::kUnknown:
      return "UNKNOWN";
    case HealthState::kServing:
      return "SERVING";
    case HealthState::kNotServing:
      return "NOT_SERVING";
    case HealthState::kServiceUnknown:
      return "SERVICE_UNKNOWN";
  }
  return "UNKNOWN";
}

std::string_view RobotRoleName(RobotRole role) {
  switch (role) {
    case RobotRole::kMapper:
      return "mapper";
    case RobotRole::kLocalizeOnly:
      return "localize-only";
    case RobotRole::kViewer:
      return "viewer";
    case RobotRole::kUnspecified:
      break;
  }
  return "unspecified";
}

std::optional<RobotRole> ParseRobotRole(std::string_view name) {
  for (RobotRole role : {RobotRole::kMapper, RobotRole::kLocalizeOnly, RobotRole::kViewer}) {
    if (name == RobotRoleName(role)) return role;
  }
  return std::nullopt;
}

std::string_view PoseSourceName(PoseSource source) {
  switch (source) {
    case PoseSource::kProvided:
      return "PROVIDED";
    case PoseSource::kLocalized:
      return "LOCALIZED";
    case PoseSource::kOdometry:
      return "ODOMETRY";
    case PoseSource::kRegistered:
      return "REGISTERED";
    case PoseSource::kUnspecified:
      break;
  }
  return "UNSPECIFIED";
}

std::string_view ExportFormatName(ExportFormat format) {
  switch (format) {
    case ExportFormat::kOctomapBt:
      return "bt";
    case ExportFormat::kOctomapOt:
      return "ot";
    case ExportFormat::kPly:
      return "ply";
  }
  return "?";
}

std::optional<ExportFormat> ParseExportFormat(std::string_view name) {
  for (ExportFormat f : {ExportFormat::kOctomapBt, ExportFormat::kOctomapOt, ExportFormat::kPly}) {
    if (name == ExportFormatName(f)) return f;
  }
  return std::nullopt;
}

MapClient::MapClient(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
MapClient::MapClient(MapClient&&) noexcept = default;
MapClient& MapClient::operator=(MapClient&&) noexcept = default;
MapClient::~MapClient() = default;

StatusOr<MapClient> MapClient::Connect(const std::string& target, const ClientOptions& options) {
  if (target.empty()) return InvalidArgumentError("target: must not be empty");
  if (!std::isfinite(options.timeout_s) || options.timeout_s <= 0.0 ||
      options.timeout_s > kMaxTimeoutS) {
    return InvalidArgumentError("timeout_s: expected a number in (0, " +
                                std::to_string(kMaxTimeoutS) + "], got " +
                                std::to_string(options.timeout_s));
  }
  auto impl = std::make_unique<Impl>();
  impl->target = target;
  impl->options = options;
  grpc::ChannelArguments args;
  // Scan frames (2 MB for a KITTI sweep) and region answers exceed gRPC's 4 MB default receive
  // limit only for large queries; the server bounds what it sends, so the client accepts it.
  args.SetMaxReceiveMessageSize(-1);
  args.SetMaxSendMessageSize(-1);
  std::shared_ptr<grpc::ChannelCredentials> credentials = grpc::InsecureChannelCredentials();
  if (options.tls) {
    grpc::SslCredentialsOptions ssl;
    ssl.pem_root_certs = options.tls_root_certs_pem;
    credentials = grpc::SslCredentials(ssl);
  }
  impl->channel = grpc::CreateCustomChannel(target, credentials, args);
  impl->health = health_v1::Health::NewStub(impl->channel);
  impl->admin = v1::AdminService::NewStub(impl->channel);
  impl->map = v1::MapService::NewStub(impl->channel);
  impl->localization = v1::LocalizationService::NewStub(impl->channel);
  impl->ingest = v1::IngestService::NewStub(impl->channel);
  return MapClient(std::move(impl));
}

const std::string& MapClient::target() const { return impl_->target; }
const ClientOptions& MapClient::options() const { return impl_->options; }

StatusOr<HealthState> MapClient::Health(const std::string& service) const {
  grpc::ClientContext context;
  impl_->Prepare(&context);
  health_v1::HealthCheckRequest request;
  request.set_service(service);
  health_v1::HealthCheckResponse response;
  const grpc::Status status = impl_->health->Check(&context, request, &response);
  // The health protocol answers NOT_FOUND for a service the server does not know.
  if (status.error_code() == grpc::StatusCode::NOT_FOUND) return HealthState::kServiceUnknown;
  if (!status.ok()) return FromGrpcStatus(status);
  switch (response.status()) {
    case health_v1::HealthCheckResponse::SERVING:
      return HealthState::kServing;
    case health_v1::HealthCheckResponse::NOT_SERVING:
      return HealthState::kNotServing;
    case health_v1::HealthCheckResponse::SERVICE_UNKNOWN:
      return HealthState::kServiceUnknown;
    default:
      return HealthState::kUnknown;
  }
}

StatusOr<MapInfo> MapClient::CreateMap(const MapSpec& spec) const {
  grpc::ClientContext context;
  impl_->Prepare(&context);
  v1::CreateMapRequest request;
  request.set_map_id(spec.map_id);
  if (spec.origin) ToProto(*spec.origin, request.mutable_origin());
  request.set_voxel_size_m(spec.voxel_size_m);
  request.set_max_range_m(spec.max_range_m);
  request.set_osm_path(spec.osm_path);
  request.set_ray_tracing(spec.ray_tracing);
  request.set_road_layer(spec.road_layer);
  v1::MapInfo response;
  const grpc::Status status = impl_->admin->CreateMap(&context, request, &response);
  if (!status.ok()) return FromGrpcStatus(status);
  return FromProto(response);
}

StatusOr<std::vector<MapInfo>> MapClient::ListMaps() const {
  grpc::ClientContext context;
  impl_->Prepare(&context);
  v1::ListMapsResponse response;
  const grpc::Status status = impl_->admin->ListMaps(&context, v1::ListMapsRequest(), &response);
  if (!status.ok()) return FromGrpcStatus(status);
  std::vector<MapInfo> maps;
  for (const v1::MapInfo& info : response.maps()) maps.push_back(FromProto(info));
  return maps;
}

Status MapClient::DeleteMap(const std::string& map_id) const {
  grpc::ClientContext context;
  impl_->Prepare(&context);
  v1::DeleteMapRequest request;
  request.set_map_id(map_id);
  v1::DeleteMapResponse response;
  return FromGrpcStatus(impl_->admin->DeleteMap(&context, request, &response));
}

StatusOr<std::string> MapClient::RegisterRobot(const std::string& robot_id,
                                               const std::string& map_id, RobotRole role) const {
  grpc::ClientContext context;
  impl_->Prepare(&context);
  v1::RegisterRobotRequest request;
  request.set_robot_id(robot_id);
  request.set_map_id(map_id);
  request.set_role(static_cast<v1::RobotRole>(role));
  v1::RegisterRobotResponse response;
  const grpc::Status status = impl_->admin->RegisterRobot(&context, request, &response);
  if (!status.ok()) return FromGrpcStatus(status);
  return response.token();
}

StatusOr<std::string> MapClient::RotateRobotToken(const std::string& robot_id, const std::string& map_id) const {
  grpc::ClientContext context;
  impl_->Prepare(&context);
  v1::RotateRobotTokenRequest request;
  request.set_robot_id(robot_id);
  request.set_map_id(map_id);
  v1::RegisterRobotResponse response;
  const grpc::Status status = impl_->admin->RotateRobotToken(&context, request, &response);
  if (!status.ok()) return FromGrpcStatus(status);
  return response.token();
}

Status MapClient::RevokeRobot(const std::string& robot_id, const std::string& map_id) const {
  grpc::ClientContext context;
  impl_->Prepare(&context);
  v1::RevokeRobotRequest request;
  request.set_robot_id(robot_id);
  request.set_map_id(map_id);
  v1::RevokeRobotResponse response;
  return FromGrpcStatus(impl_->admin->RevokeRobot(&context, request, &response));
}

StatusOr<std::vector<RobotInfo>> MapClient::ListRobots(const std::string& map_id) const {
  grpc::ClientContext context;
  impl_->Prepare(&context);
  v1::ListRobotsRequest request;
  request.set_map_id(map_id);
  v1::ListRobotsResponse response;
  const grpc::Status status = impl_->admin->ListRobots(&context, request, &response);
  if (!status.ok()) return FromGrpcStatus(status);
  std::vector<RobotInfo> robots;
  for (const v1::RobotInfo& info : response.robots()) {
    RobotInfo& robot = robots.emplace_back();
    robot.robot_id = info.robot_id();
    robot.map_id = info.map_id();
    robot.role = FromProto(info.role());
    robot.last_durable_seq = info.last_durable_seq();
    robot.connected = info.connected();
    for (const v1::ProbabilitiesSourceRun& run : info.probabilities_sources()) {
      robot.probabilities_sources.push_back({run.source(), run.first_seq(), run.last_seq(), run.frames()});
    }
  }
  return robots;
}

StatusOr<Region> MapClient::GetRegion(const RegionQuery& query) const {
  if (!IsFiniteBox(query.box_map)) return InvalidArgumentError("box_map: values must be finite");
  grpc::ClientContext context;
  impl_->Prepare(&context);
  v1::GetRegionRequest request;
  request.set_map_id(query.map_id);
  v1::Box3* box = request.mutable_box_map();
  box->mutable_min_m()->set_x(query.box_map.min_x_m);
  box->mutable_min_m()->set_y(query.box_map.min_y_m);
  box->mutable_min_m()->set_z(query.box_map.min_z_m);
  box->mutable_max_m()->set_x(query.box_map.max_x_m);
  box->mutable_max_m()->set_y(query.box_map.max_y_m);
  box->mutable_max_m()->set_z(query.box_map.max_z_m);
  request.set_lod(query.lod);
  request.mutable_filter()->set_min_reflectance(query.min_reflectance);
  for (DynamicType type : query.types) {
    // The core enum counts from 0 (static); the proto reserves 0 for UNSPECIFIED.
    request.mutable_filter()->add_types(static_cast<v1::DynamicType>(static_cast<int>(type) + 1));
  }
  request.set_max_cells(query.max_cells);
  request.set_page_token(query.page_token);
  v1::GetRegionResponse response;
  const grpc::Status status = impl_->map->GetRegion(&context, request, &response);
  if (!status.ok()) return FromGrpcStatus(status);
  StatusOr<std::vector<PackedCell>> cells = DecodeCells(response.cells());
  if (!cells.ok()) return cells.status();
  Region region;
  region.map_version = response.map_version();
  region.cell_size_m = response.cells().cell_size_m();
  region.cells = std::move(*cells);
  region.truncated = response.truncated();
  region.next_page_token = response.next_page_token();
  return region;
}

Status MapClient::ForEachRegionPage(const RegionQuery& query,
                                    const std::function<bool(const Region& page)>& page) const {
  RegionQuery next = query;
  while (true) {
    StatusOr<Region> region = GetRegion(next);
    if (!region.ok()) return region.status();
    if (!page(*region) || !region->truncated) return Status::Ok();
    if (region->next_page_token.empty()) return InternalError("region: a truncated answer without a next_page_token");
    next.page_token = region->next_page_token;
  }
}

StatusOr<Region> MapClient::GetWholeRegion(const RegionQuery& query) const {
  Region whole;
  bool first = true;
  const Status status = ForEachRegionPage(query, [&](const Region& page) {
    if (first) {
      whole.map_version = page.map_version;
      whole.cell_size_m = page.cell_size_m;
      first = false;
    }
    whole.cells.insert(whole.cells.end(), page.cells.begin(), page.cells.end());
    return true;
  });
  if (!status.ok()) return status;
  return whole;
}

StatusOr<Costmap> MapClient::GetCostmap(const CostmapQuery& query) const {
  v1::GetCostmapRequest request;
  request.set_map_id(query.map_id);
  request.mutable_box_map()->mutable_min_m()->set_x(query.min_x_m);
  request.mutable_box_map()->mutable_min_m()->set_y(query.min_y_m);
  request.mutable_box_map()->mutable_max_m()->set_x(query.max_x_m);
  request.mutable_box_map()->mutable_max_m()->set_y(query.max_y_m);
  request.set_z_min_m(query.z_min_m);
  request.set_z_max_m(query.z_max_m);
  request.set_resolution_m(query.resolution_m);
  Costmap costmap;
  // The server answers a large grid in bands of whole rows; they stack in y.
  while (true) {
    grpc::ClientContext context;
    impl_->Prepare(&context);
    v1::GetCostmapResponse response;
    const grpc::Status status = impl_->map->GetCostmap(&context, request, &response);
    if (!status.ok()) return FromGrpcStatus(status);
    const uint64_t cells = uint64_t{response.width()} * response.height();
    if (response.occupancy().size() != cells || response.dominant_type().size() != cells) {
      return InternalError("costmap: expected width * height = " + std::to_string(cells) +
                           " bytes of occupancy and dominant_type, got " + std::to_string(response.occupancy().size()) +
                           " and " + std::to_string(response.dominant_type().size()));
    }
    if (response.first_row() == 0) {
      costmap.map_version = response.map_version();
      costmap.origin_x_m = response.origin_map_m().x();
      costmap.origin_y_m = response.origin_map_m().y();
      costmap.resolution_m = response.resolution_m();
      costmap.width = response.width();
    } else if (response.width() != costmap.width || response.first_row() != costmap.height) {
      return InternalError("costmap: band at row " + std::to_string(response.first_row()) + " does not continue the " +
                           std::to_string(costmap.height) + " rows of width " + std::to_string(costmap.width) + " so far");
    }
    costmap.height += response.height();
    costmap.occupancy.insert(costmap.occupancy.end(), response.occupancy().begin(), response.occupancy().end());
    costmap.dominant_type.insert(costmap.dominant_type.end(), response.dominant_type().begin(),
                                 response.dominant_type().end());
    if (!response.truncated()) return costmap;
    request.set_page_token(response.next_page_token());
  }
}

Status MapClient::StreamChanges(const std::string& map_id, uint64_t since_version,
                                const std::function<bool(const BlockChange&)>& on_change) const {
  grpc::ClientContext context;
  impl_->AddToken(&context);
  v1::StreamChangesRequest request;
  request.set_map_id(map_id);
  request.set_since_version(since_version);
  std::unique_ptr<grpc::ClientReader<v1::BlockChange>> reader =
      impl_->map->StreamChanges(&context, request);
  v1::BlockChange message;
  bool stopped = false;
  Status decode_error;
  while (reader->Read(&message)) {
    BlockChange change;
    change.bx = message.key().bx();
    change.by = message.key().by();
    change.bz = message.key().bz();
    change.version = message.version();
    change.cell_size_m = message.cells().cell_size_m();
    StatusOr<std::vector<PackedCell>> cells = DecodeCells(message.cells());
    if (!cells.ok()) {
      decode_error = cells.status();
      context.TryCancel();
      break;
    }
    change.cells = std::move(*cells);
    if (!on_change(change)) {
      stopped = true;
      context.TryCancel();
      break;
    }
  }
  if (stopped || !decode_error.ok()) {
    while (reader->Read(&message)) {
    }
  }
  const grpc::Status status = reader->Finish();
  if (!decode_error.ok()) return decode_error;
  if (stopped) return Status::Ok();
  return FromGrpcStatus(status);
}

StatusOr<ExportResult> MapClient::ExportMap(const std::string& map_id, ExportFormat format,
                                            const std::string& out_path) const {
  grpc::ClientContext context;
  impl_->AddToken(&context);
  v1::ExportMapRequest request;
  request.set_map_id(map_id);
  request.set_format(static_cast<v1::ExportFormat>(format));
  std::ofstream out(out_path, std::ios::binary | std::ios::trunc);
  if (!out) return UnavailableError(out_path + ": cannot open for writing");
  std::unique_ptr<grpc::ClientReader<v1::ExportChunk>> reader =
      impl_->map->ExportMap(&context, request);
  ExportResult result;
  v1::ExportChunk chunk;
  bool write_failed = false;
  while (reader->Read(&chunk)) {
    result.map_version = chunk.map_version();
    out.write(chunk.data().data(), static_cast<std::streamsize>(chunk.data().size()));
    if (!out) {
      write_failed = true;
      context.TryCancel();
      while (reader->Read(&chunk)) {
      }
      break;
    }
    result.bytes_written += chunk.data().size();
  }
  const grpc::Status status = reader->Finish();
  out.close();
  Status error;
  if (write_failed || !out) {
    error = UnavailableError(out_path + ": write failed after " +
                             std::to_string(result.bytes_written) + " bytes");
  } else if (!status.ok()) {
    error = FromGrpcStatus(status);
  }
  if (!error.ok()) {
    std::error_code ignored;
    std::filesystem::remove(out_path, ignored);
    return error;
  }
  return result;
}

StatusOr<Pose> MapClient::GetPose(const std::string& robot_id,
                                  std::optional<double> timestamp_s) const {
  grpc::ClientContext context;
  impl_->Prepare(&context);
  v1::GetPoseRequest request;
  request.set_robot_id(robot_id);
  if (timestamp_s) request.set_timestamp_s(*timestamp_s);
  v1::PoseEstimate response;
  const grpc::Status status = impl_->localization->GetPose(&context, request, &response);
  if (!status.ok()) return FromGrpcStatus(status);
  return FromProto(response);
}

Status MapClient::StreamPoses(const std::vector<std::string>& robot_ids,
                              const std::function<bool(const Pose&)>& on_pose) const {
  grpc::ClientContext context;
  impl_->AddToken(&context);
  v1::StreamPosesRequest request;
  for (const std::string& id : robot_ids) request.add_robot_ids(id);
  std::unique_ptr<grpc::ClientReader<v1::PoseEstimate>> reader =
      impl_->localization->StreamPoses(&context, request);
  v1::PoseEstimate message;
  bool stopped = false;
  while (reader->Read(&message)) {
    if (!on_pose(FromProto(message))) {
      stopped = true;
      context.TryCancel();
      break;
    }
  }
  if (stopped) {
    while (reader->Read(&message)) {
    }
  }
  const grpc::Status status = reader->Finish();
  if (stopped) return Status::Ok();
  return FromGrpcStatus(status);
}

}  // namespace mapserver::client
