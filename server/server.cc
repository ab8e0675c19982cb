#include "server/server.h"

#include <google/protobuf/descriptor.h>
#include <grpcpp/ext/proto_server_reflection_plugin.h>
#include <grpcpp/health_check_service_interface.h>
#include <grpcpp/security/server_credentials.h>
#include <grpcpp/server.h>
#include <grpcpp/server_builder.h>
#include <httplib.h>
#include <spdlog/spdlog.h>
#include <sys/socket.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <system_error>
#include <utility>

#include "server/api/admin_service.h"
#include "server/api/auth.h"
#include "server/api/http_api.h"
#include "server/api/http_health.h"
#include "server/api/ingest_service.h"
#include "server/api/localization_service.h"
#include "server/api/map_service.h"
#include "server/api/planning_service.h"
#include "server/core/dynamics/estimators.h"
#include "server/ingest_hub.h"
#include "server/map_runtime.h"

namespace mapserver {
namespace {

// How long Start waits for the HTTP accept loop to come up before giving up.
constexpr auto kHttpStartTimeout = std::chrono::seconds(5);
// Idle keep-alive HTTP connections are closed after this long; it also bounds how long
// stopping HTTP can take.
constexpr time_t kHttpKeepAliveTimeoutS = 2;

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
  auto runtime = MapRuntime::Open(options);
  if (!runtime.ok()) return runtime.status();
  runtime_ = std::move(*runtime);
  IngestHubOptions hub_options;
  hub_options.dynamics = config_.dynamics;
  hub_options.limits.max_points_per_frame = static_cast<uint32_t>(config_.limits.max_points_per_frame);
  hub_options.commit_threads = config_.pipeline.workers;
  dynamics::SetInferenceThreads(config_.pipeline.inference_threads);
  hub_options.road_model_path =
      config_.localization.road_model.empty() ? std::string(MAPSERVER_DEFAULT_ROAD_MODEL) : config_.localization.road_model;
  hub_ = std::make_unique<IngestHub>(*runtime_, hub_options);
  // Frames that were durable but not flushed before the last stop are integrated again, in log
  // order, before anything is served.
  return runtime_->ReplayScanLogs(
      [this](MapHandle& map, const storage::LogRecord& record) { return hub_->ReplayRecord(map, record); });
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
  spdlog::info("read-only viewer token: {}", viewer_path);
  auth_ = std::make_unique<api::Authenticator>(std::move(options), runtime_.get());
  return Status::Ok();
}

namespace {

// The contents of a PEM file named by `key`; FAILED_PRECONDITION naming key and file.
StatusOr<std::string> ReadPemFile(const std::string& key, const std::string& path) {
  std::ifstream file(path, std::ios::binary);
  std::ostringstream text;
  if (file) text << file.rdbuf();
  if (!file || text.str().empty()) {
    return FailedPreconditionError(key + ": cannot read " + path);
  }
  return text.str();
}

}  // namespace

Status MapServer::StartGrpc() {
  MAPSERVER_RETURN_IF_ERROR(CheckServiceDescriptors());
  // Both are process-wide switches that a ServerBuilder reads when it is constructed.
  grpc::EnableDefaultHealthCheckService(true);
  grpc::reflection::InitProtoReflectionServerBuilderPlugin();

  api::IngestServiceImpl::Limits limits;
  limits.max_points_per_frame = static_cast<uint32_t>(config_.limits.max_points_per_frame);
  limits.max_frames_per_s = config_.limits.max_frames_per_s;
  const api::Authenticator* auth = auth_.get();
  services_.push_back(std::make_unique<api::IngestServiceImpl>(runtime_.get(), hub_.get(), limits, auth));
  services_.push_back(std::make_unique<api::MapServiceImpl>(
      runtime_.get(), static_cast<size_t>(config_.grpc.max_message_bytes), auth));
  services_.push_back(std::make_unique<api::LocalizationServiceImpl>(runtime_.get(), hub_.get(), auth));
  services_.push_back(std::make_unique<api::PlanningServiceImpl>(runtime_.get(), auth));
  services_.push_back(std::make_unique<api::AdminServiceImpl>(runtime_.get(), auth));

  const std::string address = JoinHostPort(config_.grpc.listen_address, config_.grpc.port);
  grpc::ServerBuilder builder;
  // gRPC sets SO_REUSEPORT by default: a second server on the same port would bind too and
  // silently share the traffic.
  builder.AddChannelArgument(GRPC_ARG_ALLOW_REUSEPORT, 0);
  std::shared_ptr<grpc::ServerCredentials> credentials = grpc::InsecureServerCredentials();
  if (!config_.tls.cert_file.empty()) {
    auto cert = ReadPemFile("tls.cert_file", config_.tls.cert_file);
    if (!cert.ok()) return cert.status();
    auto key = ReadPemFile("tls.key_file", config_.tls.key_file);
    if (!key.ok()) return key.status();
    grpc::SslServerCredentialsOptions ssl;
    ssl.pem_key_cert_pairs.push_back({*key, *cert});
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
  if (config_.tls.cert_file.empty()) {
    http_server_ = std::make_unique<httplib::Server>();
  } else {
    auto ssl = std::make_unique<httplib::SSLServer>(config_.tls.cert_file.c_str(), config_.tls.key_file.c_str());
    if (!ssl->is_valid()) {
      return FailedPreconditionError("tls.cert_file / tls.key_file: not a valid PEM certificate and key (" +
                                     config_.tls.cert_file + ", " + config_.tls.key_file + ")");
    }
    http_server_ = std::move(ssl);
  }
  const auto threads = static_cast<size_t>(config_.http.threads);
  http_server_->new_task_queue = [threads] { return new httplib::ThreadPool(threads); };
  http_server_->set_keep_alive_timeout(kHttpKeepAliveTimeoutS);
  // httplib's default sets SO_REUSEPORT, which would let a second server bind the same port
  // and silently take half the requests. SO_REUSEADDR alone still allows a quick restart.
  http_server_->set_socket_options([](socket_t socket) {
    const int yes = 1;
    setsockopt(socket, SOL_SOCKET, SO_REUSEADDR, &yes, sizeof(yes));
  });
  api::AddHealthRoutes(*http_server_, [this] { return ready_.load(); });
  api::HttpApiOptions api_options;
  api_options.max_message_bytes = static_cast<size_t>(config_.grpc.max_message_bytes);
  api_options.auth = auth_.get();
  api_options.max_body_bytes = static_cast<size_t>(config_.http.max_body_bytes);
  api_options.web_dir = config_.http.web_dir.empty() ? std::string(MAPSERVER_DEFAULT_WEB_DIR) : config_.http.web_dir;
  api::AddApiRoutes(*http_server_, runtime_.get(), hub_.get(), api_options);

  const std::string& host = config_.http.listen_address;
  if (config_.http.port == 0) {
    http_port_ = http_server_->bind_to_any_port(host);
  } else {
    http_port_ = http_server_->bind_to_port(host, config_.http.port) ? config_.http.port : -1;
  }
  if (http_port_ <= 0) {
    http_port_ = 0;
    http_server_.reset();
    return UnavailableError("http: cannot listen on " + JoinHostPort(host, config_.http.port) +
                            " (address in use or not local?)");
  }

  http_thread_ = std::thread([this] {
    if (!http_server_->listen_after_bind()) spdlog::error("http: accept loop failed");
    http_loop_done_ = true;
  });
  // httplib's stop() is a no-op until the accept loop runs, so wait for it: a Shutdown right
  // after Start must not leave the loop running forever.
  const auto deadline = std::chrono::steady_clock::now() + kHttpStartTimeout;
  while (!http_server_->is_running() && !http_loop_done_) {
    if (std::chrono::steady_clock::now() > deadline) {
      return InternalError("http: accept loop did not start within 5 s");
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(1));
  }
  if (http_loop_done_) return InternalError("http: accept loop ended at start");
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
    // Poll until the loop has really gone: a stop() that raced its start would be lost.
    while (http_thread_.joinable() && !http_loop_done_) {
      http_server_->stop();
      std::this_thread::sleep_for(std::chrono::milliseconds(5));
    }
    if (http_thread_.joinable()) http_thread_.join();
    spdlog::info("HTTP stopped");
  }
  if (hub_ != nullptr) {
    hub_->Stop();  // frames still queued are in the scan log and replayed at the next start
    hub_.reset();
    spdlog::info("integrators stopped");
  }
  if (runtime_ != nullptr) {
    const Status closed = runtime_->Close();
    if (!closed.ok()) spdlog::error("final map flush failed: {}", closed.ToString());
    runtime_.reset();
    spdlog::info("maps flushed, storage closed");
  }
}

}  // namespace mapserver
