#include "server/server.h"

#include <google/protobuf/descriptor.h>
#include <grpcpp/ext/proto_server_reflection_plugin.h>
#include <grpcpp/health_check_service_interface.h>
#include <grpcpp/security/server_credentials.h>
#include <grpcpp/server.h>
#include <grpcpp/server_builder.h>
#include <spdlog/spdlog.h>

#include <chrono>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <optional>
#include <sstream>
#include <system_error>
#include <utility>

#include "server/api/admin_service.h"
#include "server/api/auth.h"
#include "server/api/http_api.h"
#include "server/api/ingest_service.h"
#include "server/api/localization_service.h"
#include "server/api/map_service.h"
#include "server/api/planning_service.h"
#include "server/core/dynamics/estimators.h"
#include "server/data_dir.h"
#include "server/http/http_server.h"
#include "server/http/tls_files.h"
#include "server/core/mapping/map_evidence.h"
#include "server/ingest_hub.h"
#include "server/map_runtime.h"

namespace mapserver {
namespace {

// The fully qualified names of the services health reports on (besides "" for the server).
std::vector<std::string> ServiceNames() {
  return {
      api::v1::IngestService::service_full_name(),
      api::v1::MapService::service_full_name(),
      api::v1::LocalizationService::service_full_name(),
      api::v1::PlanningService::service_full_name(),
      api::v1::AdminService::service_full_name(),
  };
}

// Server reflection serves the descriptors that the generated code registers when it is linked
// in. A file whose messages the server never constructs (Ingest's, while its reactor does not
// read yet) would be dropped from the static library by the linker, and reflection would not
// know its service. Referencing one message per file keeps every file linked; checking that the
// file has the service guards the names above.
Status CheckServiceDescriptors() {
  const std::vector<std::pair<const google::protobuf::FileDescriptor*, const char*>> files = {
      {api::v1::IngestRequest::descriptor()->file(), "IngestService"},
      {api::v1::GetRegionRequest::descriptor()->file(), "MapService"},
      {api::v1::GetPoseRequest::descriptor()->file(), "LocalizationService"},
      {api::v1::PlanRouteRequest::descriptor()->file(), "PlanningService"},
      {api::v1::CreateMapRequest::descriptor()->file(), "AdminService"},
  };
  for (const auto& [file, service] : files) {
    if (file->FindServiceByName(service) == nullptr) {
      return InternalError("grpc: " + file->name() + " has no service " + service);
    }
  }
  return Status::Ok();
}

service::AnswerLimits AnswerLimitsOf(const ServerConfig& config) {
  service::AnswerLimits limits;
  limits.max_message_bytes = static_cast<size_t>(config.grpc.max_message_bytes);
  limits.max_region_cells = static_cast<size_t>(config.limits.max_region_cells);
  limits.max_costmap_cells = static_cast<size_t>(config.limits.max_costmap_cells);
  return limits;
}

}  // namespace

std::string JoinHostPort(const std::string& host, int port) {
  const bool bracket = host.find(':') != std::string::npos && host.front() != '[';
  return (bracket ? "[" + host + "]" : host) + ":" + std::to_string(port);
}

MapServer::MapServer(ServerConfig config) : config_(std::move(config)) {}

MapServer::~MapServer() { Shutdown(); }

StatusOr<std::unique_ptr<MapServer>> MapServer::Start(const ServerConfig& config) {
  MAPSERVER_RETURN_IF_ERROR(ValidateServerConfig(config));

  std::error_code error;
  std::filesystem::create_directories(config.data_dir, error);
  if (error) {
    return FailedPreconditionError("data_dir " + config.data_dir +
                                   ": cannot create: " + error.message());
  }

  std::unique_ptr<MapServer> server(new MapServer(config));
  MAPSERVER_RETURN_IF_ERROR(server->OpenRuntime());
  MAPSERVER_RETURN_IF_ERROR(server->SetUpAuth());
  MAPSERVER_RETURN_IF_ERROR(server->StartGrpc());
  MAPSERVER_RETURN_IF_ERROR(server->StartHttp());
  server->ready_ = true;
  return server;
}

Status MapServer::OpenRuntime() {
  MapRuntime::Options options;
  options.data_dir = config_.data_dir;
  options.flush_interval_s = config_.storage.flush_interval_s;
  options.default_ray_tracing = *mapping::ParseRayTracing(config_.maps.ray_tracing);  // validated by the config
  options.wal_recovery = *storage::ParseWalRecovery(config_.storage.wal_recovery);       // likewise
  options.refuse_lost_frames = config_.storage.on_lost_frames == "refuse";
  options.memory_budget_bytes = MemoryBudgetBytes(config_.maps.memory_budget_bytes);
  // The server owns the storage (the data folder's, or the JetStream deployment's); the runtime
  // works on its stores.
  std::optional<MapRuntime::Stores> stores;
  if (config_.storage.engine == "jetstream") {
    storage::JetStreamOptions jetstream;
    jetstream.url = config_.storage.jetstream_url;
    jetstream.replicas = config_.storage.jetstream_replicas;
    jetstream.max_log_bytes = config_.storage.jetstream_max_log_bytes;
    jetstream.lease_ttl_s = config_.storage.jetstream_lease_ttl_s;
    jetstream.node_id = config_.storage.node_id;
    auto storage = storage::JetStreamStorage::Open(jetstream);
    if (!storage.ok()) return storage.status();
    stores.emplace(StoresOf(**storage));
    storage::JetStreamScanLog* log = (*storage)->scan_log.get();
    storage_ = std::shared_ptr<storage::JetStreamStorage>(std::move(*storage));
    storage_health_ = std::make_unique<StorageHealth>([log] { return log->Ping(1.0); }, std::chrono::seconds(1));
  } else {
    auto storage = OpenDataDirStorage(options.data_dir, options.wal_recovery);
    if (!storage.ok()) return storage.status();
    stores.emplace(StoresOf(**storage));
    storage_ = std::shared_ptr<storage::RocksDbStorage>(std::move(*storage));
  }
  auto runtime = MapRuntime::Open(options, *stores);
  if (!runtime.ok()) return runtime.status();
  runtime_ = std::move(*runtime);
  IngestHubOptions hub_options;
  hub_options.dynamics = config_.dynamics;
  if (config_.dynamics.map_evidence) {
    const std::string path = config_.dynamics.map_evidence_model.empty()
                                 ? config_.dynamics.ResolvedModelDir() + "/map_evidence.json"
                                 : config_.dynamics.map_evidence_model;
    auto model = mapping::LoadMapEvidenceModel(path);
    if (!model.ok()) {
      return Status(model.status().code(), "dynamics.map_evidence_model: " + model.status().message());
    }
    hub_options.map_evidence = std::make_shared<const mapping::MapEvidenceModel>(*model);
  }
  hub_options.limits.max_points_per_frame = static_cast<uint32_t>(config_.limits.max_points_per_frame);
  hub_options.commit_threads = config_.pipeline.workers;
  hub_options.estimate_workers = config_.pipeline.estimate_workers;
  hub_options.thread_nice = config_.pipeline.nice;
  dynamics::SetInferenceThreads(config_.pipeline.inference_threads);
  hub_options.road_model_path =
      config_.localization.road_model.empty()
          ? localization::RoadModelPathFor(MAPSERVER_DEFAULT_ROAD_MODEL_DIR, config_.dynamics.image.height)
          : config_.localization.road_model;
  hub_options.scan_to_map = config_.localization.scan_to_map;
  hub_options.sweep.enabled = config_.localization.sweep_compensation;
  hub_options.sweep.period_s = config_.localization.sweep_period_s;
  hub_ = std::make_unique<IngestHub>(*runtime_, hub_options);
  runtime_->SetCheckpointSource(hub_.get());
  // Each robot's pipeline continues from its state as of the stored map (exact recovery), then
  // the frames that were durable but not flushed before the last stop are integrated again, in
  // log order, before anything is served.
  for (const MapSettings& settings : runtime_->ListMaps()) {
    auto map = runtime_->FindMap(settings.map_id);
    if (!map.ok()) return map.status();
    auto checkpoints = runtime_->map_store().Checkpoints(settings.map_id);
    if (!checkpoints.ok()) return checkpoints.status();
    hub_->RestoreCheckpoints(*map, *checkpoints);
  }
  if (runtime_->scan_log().SharedByNodes()) {
    // The maps another node writes are read, not replayed, here.
    ClusterSyncOptions cluster;
    cluster.refresh_period_s = config_.storage.cluster_refresh_interval_s;
    cluster.on_lost_writer = [](const std::string& map_id) {
      spdlog::critical("map {}: exiting so that the supervisor restarts this node as the map's reader (its copy "
                       "holds frames that the new writer integrates from the log)", map_id);
      std::_Exit(75);  // EX_TEMPFAIL: nothing acknowledged is lost, the frames are in the log
    };
    cluster_ = std::make_unique<ClusterSync>(*runtime_, *hub_, std::move(cluster));
    MAPSERVER_RETURN_IF_ERROR(cluster_->ClaimAll());
  }
  MAPSERVER_RETURN_IF_ERROR(runtime_->ReplayScanLogs(
      [this](MapHandle& map, const storage::LogRecord& record) { return hub_->ReplayRecord(map, record); }));
  if (cluster_ != nullptr) cluster_->Start();
  return Status::Ok();
}

Status MapServer::SetUpAuth() {
  if (!config_.auth.enabled) {
    spdlog::warn("auth.enabled is false: every caller may ingest, query and administer");
    return Status::Ok();
  }
  api::AuthOptions options;
  const std::filesystem::path dir(config_.data_dir);
  if (config_.auth.admin_token.empty()) {
    const std::string path = (dir / "admin.token").string();
    auto token = api::LoadOrCreateTokenFile(path);
    if (!token.ok()) return token.status();
    options.admin_tokens.push_back(*token);
    spdlog::info("admin token: {}", path);
  } else {
    options.admin_tokens.push_back(config_.auth.admin_token);
  }
  const std::string viewer_path = (dir / "viewer.token").string();
  auto viewer = api::LoadOrCreateTokenFile(viewer_path);
  if (!viewer.ok()) return viewer.status();
  options.viewer_tokens = config_.auth.viewer_tokens;
  options.viewer_tokens.push_back(*viewer);
  options.robots_read_all_maps = config_.auth.robot_tokens_read_all_maps;
  spdlog::info("read-only viewer token: {}", viewer_path);
  auth_ = std::make_unique<api::Authenticator>(std::move(options), runtime_.get());
  return Status::Ok();
}

Status MapServer::StartGrpc() {
  MAPSERVER_RETURN_IF_ERROR(CheckServiceDescriptors());
  // Both are process-wide switches that a ServerBuilder reads when it is constructed.
  grpc::EnableDefaultHealthCheckService(true);
  grpc::reflection::InitProtoReflectionServerBuilderPlugin();

  service::IngestLimits limits;
  limits.max_points_per_frame = static_cast<uint32_t>(config_.limits.max_points_per_frame);
  limits.max_frames_per_s = config_.limits.max_frames_per_s;
  limits.max_message_bytes = static_cast<uint64_t>(config_.grpc.max_message_bytes);
  const api::Authenticator* auth = auth_.get();
  services_.push_back(std::make_unique<api::IngestServiceImpl>(runtime_.get(), hub_.get(), limits, auth));
  services_.push_back(std::make_unique<api::MapServiceImpl>(runtime_.get(), AnswerLimitsOf(config_), auth));
  services_.push_back(std::make_unique<api::LocalizationServiceImpl>(runtime_.get(), hub_.get(), auth));
  services_.push_back(std::make_unique<api::PlanningServiceImpl>(runtime_.get(), auth, config_.routes.max_snap_distance_m));
  services_.push_back(std::make_unique<api::AdminServiceImpl>(runtime_.get(), auth, hub_.get()));

  const std::string address = JoinHostPort(config_.grpc.listen_address, config_.grpc.port);
  grpc::ServerBuilder builder;
  // gRPC sets SO_REUSEPORT by default: a second server on the same port would bind too and
  // silently share the traffic.
  builder.AddChannelArgument(GRPC_ARG_ALLOW_REUSEPORT, 0);
  std::shared_ptr<grpc::ServerCredentials> credentials = grpc::InsecureServerCredentials();
  if (!config_.tls.cert_file.empty() || !config_.tls.key_file.empty()) {
    // Checked here with OpenSSL: gRPC itself would only fail to listen, without the reason.
    auto files = http::LoadTlsFiles(config_.tls.cert_file, config_.tls.key_file);
    if (!files.ok()) return files.status();
    grpc::SslServerCredentialsOptions ssl;
    ssl.pem_key_cert_pairs.push_back({files->key_pem, files->cert_pem});
    credentials = grpc::SslServerCredentials(ssl);
  }
  builder.AddListeningPort(address, credentials, &grpc_port_);
  builder.SetMaxReceiveMessageSize(config_.grpc.max_message_bytes);
  builder.SetMaxSendMessageSize(config_.grpc.max_message_bytes);
  for (const auto& service : services_) builder.RegisterService(service.get());

  grpc_server_ = builder.BuildAndStart();
  if (grpc_server_ == nullptr || grpc_port_ == 0) {
    if (grpc_server_ != nullptr) grpc_server_->Shutdown();
    grpc_server_.reset();
    return UnavailableError("grpc: cannot listen on " + address +
                            " (address in use or not local?)");
  }

  grpc::HealthCheckServiceInterface* health = grpc_server_->GetHealthCheckService();
  if (health == nullptr) return InternalError("grpc: the default health service is missing");
  health->SetServingStatus("", true);
  for (const std::string& name : ServiceNames()) health->SetServingStatus(name, true);
  spdlog::info("gRPC listening on {}", grpc_endpoint());
  return Status::Ok();
}

Status MapServer::StartHttp() {
  api::HttpApiOptions api_options;
  api_options.limits = AnswerLimitsOf(config_);
  api_options.auth = auth_.get();
  api_options.web_dir = config_.http.web_dir.empty() ? std::string(MAPSERVER_DEFAULT_WEB_DIR) : config_.http.web_dir;
  api_options.health.ready = [this] { return ready_.load() && (storage_health_ == nullptr || storage_health_->ok()); };
  api_options.health.detail = [this] {
    std::string detail = storage_health_ != nullptr ? storage_health_->detail() : std::string();
    if (!detail.empty()) detail += "\n";
    for (const MapRuntime::LostFrames& lost : runtime_->lost_frames()) {
      detail += "DATA LOSS: " + lost.Describe() + " (the robot is told at its next session)\n";
    }
    return detail;
  };
  api_options.transport_stats = [this] {
    const http::Server* front = http_front_.load();
    return front != nullptr ? front->stats() : http::ServerStats{};
  };
  api_options.cluster = cluster_.get();
  api_options.max_snap_distance_m = config_.routes.max_snap_distance_m;
  api_options.max_streams = static_cast<size_t>(config_.http.max_streams);
  api_options.max_streams_per_token = static_cast<size_t>(config_.http.max_streams_per_token);
  http_router_ = api::MakeApiRouter(runtime_.get(), hub_.get(), api_options);

  const HttpConfig& c = config_.http;
  http::ServerOptions options;
  options.listen_address = c.listen_address;
  options.port = c.port;
  options.io_threads = c.io_threads;
  options.workers = c.threads;
  options.max_queued_requests = static_cast<size_t>(c.max_queued_requests);
  options.header_timeout_s = c.header_timeout_s;
  options.body_timeout_s = c.body_timeout_s;
  options.keep_alive_timeout_s = c.keep_alive_timeout_s;
  options.write_timeout_s = c.write_timeout_s;
  options.max_header_bytes = static_cast<size_t>(c.max_header_bytes);
  options.max_body_bytes = static_cast<size_t>(c.max_body_bytes);
  options.max_connections = static_cast<size_t>(c.max_connections);
  options.max_connections_per_address = static_cast<size_t>(c.max_connections_per_address);
  options.max_unauthenticated_connections = static_cast<size_t>(c.max_unauthenticated_connections);
  options.tls_cert_file = config_.tls.cert_file;
  options.tls_key_file = config_.tls.key_file;
  auto server = http::Server::Start(options, http_router_.get());
  if (!server.ok()) return server.status();
  http_server_ = std::move(*server);
  http_front_ = http_server_.get();
  http_port_ = http_server_->port();
  spdlog::info("HTTP listening on {}", http_endpoint());
  return Status::Ok();
}

std::string MapServer::grpc_endpoint() const {
  return JoinHostPort(config_.grpc.listen_address, grpc_port_);
}

std::string MapServer::http_endpoint() const {
  return JoinHostPort(config_.http.listen_address, http_port_);
}

void MapServer::Shutdown() {
  if (shut_down_) return;
  shut_down_ = true;
  ready_ = false;
  // Change streams end now rather than at the end of the grace period.
  if (runtime_ != nullptr) runtime_->BeginShutdown();
  if (grpc_server_ != nullptr) {
    if (grpc::HealthCheckServiceInterface* health = grpc_server_->GetHealthCheckService()) {
      health->SetServingStatus(false);
    }
    const auto grace = std::chrono::duration_cast<std::chrono::system_clock::duration>(
        std::chrono::duration<double>(config_.grpc.shutdown_grace_s));
    grpc_server_->Shutdown(std::chrono::system_clock::now() + grace);
    grpc_server_->Wait();
    spdlog::info("gRPC stopped");
  }
  if (http_server_ != nullptr) {
    http_front_ = nullptr;
    http_server_->Stop();
    http_server_.reset();
    spdlog::info("HTTP stopped");
  }
  if (cluster_ != nullptr) cluster_->Stop();
  if (hub_ != nullptr) {
    hub_->Stop();  // frames still queued are in the scan log and replayed at the next start
    spdlog::info("integrators stopped");
  }
  if (runtime_ != nullptr) {
    // The last flush stores the robots' checkpoints too: the hub outlives it.
    const Status closed = runtime_->Close();
    if (!closed.ok()) spdlog::error("final map flush failed: {}", closed.ToString());
    runtime_->SetCheckpointSource(nullptr);
    runtime_.reset();
  }
  cluster_.reset();
  hub_.reset();
  storage_health_.reset();
  if (storage_ != nullptr) {
    storage_.reset();  // after everything that used it
    spdlog::info("maps flushed, storage closed");
  }
}

}  // namespace mapserver
