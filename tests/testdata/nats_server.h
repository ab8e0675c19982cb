// A real nats-server with JetStream for tests: its own port and store folder, stopped (and
// killed if need be) when the object goes. The binary: $MAPSERVER_NATS_SERVER, else nats-server
// in /usr/sbin or /usr/bin (Debian's package, deploy/install-deps.sh).
// Thread-safety: one test owns each object.
#pragma once

#include <sys/types.h>

#include <memory>
#include <string>
#include <utility>
#include <vector>

#include "common/status.h"

namespace mapserver::testdata {

class NatsServer {
 public:
  // Starts a server on `port` of 127.0.0.1 (0: a free one) with JetStream storing under
  // `store_dir` and waits (up to 15 s) until it accepts clients. Its log goes to
  // `store_dir`/nats-server.log.
  static StatusOr<std::unique_ptr<NatsServer>> Start(const std::string& store_dir, int port = 0);

  // Starts `servers` servers clustered on 127.0.0.1 (free client and route ports, each routed to
  // all others, JetStream stores under `base_dir`/n<i>) and waits until each accepts clients.
  static StatusOr<std::vector<std::unique_ptr<NatsServer>>> StartCluster(const std::string& base_dir, int servers);
  // The cluster's client urls, separated by commas (JetStreamOptions::url).
  static std::string UrlsOf(const std::vector<std::unique_ptr<NatsServer>>& cluster);

  // SIGKILL and reap, as a crash would.
  void Kill();
  // After Kill: starts it again on the same port, store and routes, and waits until it accepts
  // clients.
  Status Restart();
  ~NatsServer();
  NatsServer(const NatsServer&) = delete;
  NatsServer& operator=(const NatsServer&) = delete;

  int port() const { return port_; }
  pid_t pid() const { return pid_; }
  std::string url() const { return "nats://127.0.0.1:" + std::to_string(port_); }

 private:
  NatsServer(pid_t pid, int port, std::string store_dir, std::vector<std::string> extra)
      : pid_(pid), port_(port), store_dir_(std::move(store_dir)), extra_(std::move(extra)) {}
  pid_t pid_;
  int port_;
  std::string store_dir_;
  std::vector<std::string> extra_;  // the cluster's arguments
};

}  // namespace mapserver::testdata
