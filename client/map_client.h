// C++ client of the map server: a remote API of its own (not an in-process interface), so that
// every network failure is a `Status` the caller handles, never a crash.
//
// Thread-safety: a MapClient may be used from several threads at once (gRPC channels and stubs
// are thread-safe); moving it is not thread-safe. A moved-from client may only be assigned to
// or destroyed.
#pragma once

#include <memory>
#include <string>
#include <string_view>

#include "server/core/status.h"

namespace mapserver {

struct ClientOptions {
  // Bearer token sent with every call (`authorization: Bearer <token>`); empty sends none.
  std::string token;
  // Deadline of each call [s]; must be finite and > 0.
  double timeout_s = 10.0;
};

// The answer of a health check (grpc.health.v1).
enum class HealthState { kUnknown, kServing, kNotServing, kServiceUnknown };

// "UNKNOWN", "SERVING", "NOT_SERVING", "SERVICE_UNKNOWN".
std::string_view HealthStateName(HealthState state);

class MapClient {
 public:
  // A client for the server at `target` ("host:port", or any gRPC target such as
  // "dns:///host:port"). Does not contact the server (gRPC connects on the first call and
  // reconnects as needed), so it fails only for bad arguments: INVALID_ARGUMENT naming
  // `target` or `timeout_s`.
  static StatusOr<MapClient> Connect(const std::string& target, const ClientOptions& options = {});

  MapClient(MapClient&&) noexcept;
  MapClient& operator=(MapClient&&) noexcept;
  ~MapClient();

  // The health of `service` ("" for the server as a whole, or e.g.
  // "mapserver.v1.IngestService"). A service the server does not know is kServiceUnknown (the
  // protocol's NOT_FOUND). Errors: UNAVAILABLE when the server cannot be reached,
  // DEADLINE_EXCEEDED after timeout_s, others as the server answered.
  StatusOr<HealthState> Health(const std::string& service = "") const;

  const std::string& target() const;

 private:
  struct Impl;
  explicit MapClient(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

}  // namespace mapserver
