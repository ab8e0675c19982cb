// The running server: the map runtime (maps, storage, recovery, flushing), the five
// mapserver.v1 gRPC services on it (plus gRPC health and reflection) and the HTTP endpoint. The
// runtime is opened before the services start and closed (final flush) after they stopped.
//
// Thread-safety: Start, Shutdown and the destructor are called from one thread (main); the
// accessors are safe from any thread. gRPC and HTTP run their own threads.
#pragma once

#include <atomic>
#include <memory>
#include <string>
#include <vector>

#include "server/cluster_sync.h"
#include "server/config.h"
#include "server/storage_health.h"
#include "common/status.h"

namespace grpc {
class Server;
class Service;
}  // namespace grpc

namespace mapserver::http {
class Router;
class Server;
}  // namespace mapserver::http

namespace mapserver {

class MapRuntime;
class IngestHub;
namespace storage {
class RocksDbStorage;
}
namespace api {
class Authenticator;
}

// "host:port", with an IPv6 host in brackets ("[::1]:50051").
std::string JoinHostPort(const std::string& host, int port);

class MapServer {
 public:
  // Validates `config` (INVALID_ARGUMENT naming the key), creates `data_dir` when missing
  // (FAILED_PRECONDITION when it cannot), opens the map runtime on it (its storage errors, e.g.
  // UNAVAILABLE when another server holds the data folder) and replays the scan logs, starts gRPC and HTTP listening (UNAVAILABLE when an
  // address cannot be bound, e.g. a port in use; SO_REUSEPORT is off for gRPC and HTTP so that a
  // second server cannot silently share a port). On success every service reports SERVING.
  static StatusOr<std::unique_ptr<MapServer>> Start(const ServerConfig& config);

  MapServer(const MapServer&) = delete;
  MapServer& operator=(const MapServer&) = delete;
  // Shuts down when still running.
  ~MapServer();

  // The bound ports (the actual ones when the config said 0).
  int grpc_port() const { return grpc_port_; }
  int http_port() const { return http_port_; }
  // "host:port" as bound, e.g. "127.0.0.1:50051".
  std::string grpc_endpoint() const;
  std::string http_endpoint() const;

  // The maps (for in-process tests and tools); valid until Shutdown.
  MapRuntime& runtime() { return *runtime_; }

  // Reports NOT_SERVING (gRPC health, /readyz 503), ends the change streams, stops accepting
  // calls, lets running ones finish within grpc.shutdown_grace_s and cancels the rest, stops
  // HTTP and joins its thread, then flushes every map and closes the storage. Idempotent.
  void Shutdown();

 private:
  explicit MapServer(ServerConfig config);

  Status OpenRuntime();
  Status SetUpAuth();
  Status StartGrpc();
  Status StartHttp();

  const ServerConfig config_;
  // The stores the runtime works on (outlive it): a storage::RocksDbStorage (the data folder's
  // database, server/data_dir.h) or a storage::JetStreamStorage.
  std::shared_ptr<void> storage_;
  // Probes the JetStream engine (null for RocksDB): /readyz is 503 while it does not answer.
  std::unique_ptr<StorageHealth> storage_health_;
  std::unique_ptr<MapRuntime> runtime_;
  std::unique_ptr<IngestHub> hub_;  // integrates the durable frames; stopped before the runtime
  // Cluster mode (a scan log shared by nodes): which node writes each map; stopped before the hub.
  std::unique_ptr<ClusterSync> cluster_;
  std::unique_ptr<api::Authenticator> auth_;  // null when auth.enabled is false
  std::vector<std::unique_ptr<grpc::Service>> services_;
  std::unique_ptr<grpc::Server> grpc_server_;
  std::unique_ptr<http::Router> http_router_;  // outlives http_server_
  std::unique_ptr<http::Server> http_server_;
  // What /metrics reads of the HTTP front; set once it runs (requests may come before).
  std::atomic<const http::Server*> http_front_{nullptr};
  // What /readyz answers: true between a complete start and the start of Shutdown.
  std::atomic<bool> ready_{false};
  int grpc_port_ = 0;
  int http_port_ = 0;
  bool shut_down_ = false;
};

}  // namespace mapserver
