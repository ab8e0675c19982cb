// The server's HTTP/1.1 front: event-driven (Boost.Asio / Beast), so that idle, slow or
// trickling connections and long-lived event streams cost a socket and a few kilobytes each,
// never a thread. A small worker pool runs the handlers (queries read the map there); health
// probes run inline on the I/O threads and answer even when every worker is busy.
//
// Defences, each with its config key (server/config.h, `http.*`):
// - the whole request header must arrive within header_timeout_s of the connection's accept
//   (keep_alive_timeout_s after the previous answer), the body within body_timeout_s; a write
//   that the client does not read within write_timeout_s ends the connection;
// - at most max_connections connections, max_connections_per_address from one IP address and
//   max_unauthenticated_connections that have not yet sent a request with a valid token; when
//   that last limit is reached the oldest idle unauthenticated connection is closed for a new
//   one, so that idle sockets can never lock out newcomers;
// - header size and body size limits (431 / 413 before the body is read); a full worker queue
//   answers 503 at once instead of queueing without bound.
// Streamed bodies (StreamBody in http_types.h) are written chunk by chunk, the next chunk
// produced only after the previous one was written, so a slow reader holds one chunk.
//
// Thread-safety: Start/Stop from one thread; stats() from any.
#pragma once

#include <cstddef>
#include <cstdint>
#include <memory>
#include <string>

#include "common/status.h"
#include "server/http/http_types.h"

namespace mapserver::http {

struct ServerOptions {
  std::string listen_address = "127.0.0.1";
  int port = 0;  // 0 picks a free one
  int io_threads = 2;
  int workers = 4;
  // Requests waiting for a worker beyond this are answered 503 at once.
  size_t max_queued_requests = 1024;
  double header_timeout_s = 10.0;
  double body_timeout_s = 30.0;
  double keep_alive_timeout_s = 15.0;
  double write_timeout_s = 30.0;
  size_t max_header_bytes = 16 * 1024;
  size_t max_body_bytes = 1 << 20;
  size_t max_connections = 10000;
  size_t max_connections_per_address = 1000;
  size_t max_unauthenticated_connections = 1000;
  // Bytes a StreamBody is asked for per piece.
  size_t stream_piece_bytes = 256 * 1024;
  // PEM files; both empty: plain HTTP.
  std::string tls_cert_file;
  std::string tls_key_file;
};

// Counters since Start (what /metrics reports).
struct ServerStats {
  uint64_t connections_open = 0;
  uint64_t unauthenticated_open = 0;
  uint64_t streams_open = 0;
  uint64_t accepted_total = 0;
  uint64_t rejected_per_address_total = 0;   // over max_connections_per_address
  uint64_t rejected_full_total = 0;          // over max_connections, nothing to evict
  uint64_t evicted_unauthenticated_total = 0;
  uint64_t header_timeouts_total = 0;
  uint64_t body_timeouts_total = 0;
  uint64_t write_timeouts_total = 0;
  uint64_t busy_rejections_total = 0;  // 503: the worker queue was full
  uint64_t queued_requests = 0;        // requests and stream pieces waiting for a worker now
};

class Server {
 public:
  // Binds and starts serving `router` (which must outlive the server). UNAVAILABLE naming the
  // address when it cannot be bound; FAILED_PRECONDITION naming tls.cert_file / tls.key_file
  // and OpenSSL's reason for unusable TLS files.
  static StatusOr<std::unique_ptr<Server>> Start(const ServerOptions& options, const Router* router);
  ~Server();  // Stop()s
  Server(const Server&) = delete;
  Server& operator=(const Server&) = delete;

  int port() const;
  ServerStats stats() const;
  // Stops accepting, closes every connection (streams end), waits for running handlers and
  // joins the threads. Idempotent.
  void Stop();

  struct Impl;

 private:
  explicit Server(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

}  // namespace mapserver::http
