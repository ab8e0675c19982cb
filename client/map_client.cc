#include "client/map_client.h"

#include <grpcpp/client_context.h>
#include <grpcpp/create_channel.h>
#include <grpcpp/security/credentials.h>

#include <chrono>
#include <cmath>
#include <utility>

#include "client/grpc_status.h"
#include "grpc/health/v1/health.grpc.pb.h"

namespace mapserver {
namespace {

namespace health_v1 = ::grpc::health::v1;

// A year: longer timeouts are a mistake, and chrono arithmetic must not overflow.
constexpr double kMaxTimeoutS = 365.0 * 24.0 * 3600.0;

}  // namespace

struct MapClient::Impl {
  std::string target;
  ClientOptions options;
  std::shared_ptr<grpc::Channel> channel;
  std::unique_ptr<health_v1::Health::Stub> health;

  // Every call gets the deadline and the token of the options.
  void Prepare(grpc::ClientContext* context) const {
    context->set_deadline(std::chrono::system_clock::now() +
                          std::chrono::duration_cast<std::chrono::system_clock::duration>(
                              std::chrono::duration<double>(options.timeout_s)));
    if (!options.token.empty()) context->AddMetadata("authorization", "Bearer " + options.token);
  }
};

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
  impl->channel = grpc::CreateChannel(target, grpc::InsecureChannelCredentials());
  impl->health = health_v1::Health::NewStub(impl->channel);
  return MapClient(std::move(impl));
}

const std::string& MapClient::target() const { return impl_->target; }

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

}  // namespace mapserver
