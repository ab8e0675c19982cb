#include "server/http/http_server.h"

#include <boost/asio.hpp>
#include <boost/asio/ssl.hpp>
#include <boost/beast/core.hpp>
#include <boost/beast/http.hpp>
#include <boost/beast/ssl.hpp>
#include <spdlog/spdlog.h>
#include <sys/socket.h>

#include <array>
#include <algorithm>
#include <atomic>
#include <chrono>
#include <condition_variable>
#include <cstdio>
#include <deque>
#include <exception>
#include <functional>
#include <map>
#include <mutex>
#include <optional>
#include <thread>
#include <unordered_map>
#include <utility>
#include <vector>

#include "server/http/tls_files.h"

namespace mapserver::http {
namespace {

namespace net = boost::asio;
namespace ssl = boost::asio::ssl;
namespace beast = boost::beast;
namespace bhttp = boost::beast::http;
using tcp = net::ip::tcp;
using Clock = std::chrono::steady_clock;

// How long Stop lets answers and event streams in progress finish before it closes them.
constexpr auto kStopDrain = std::chrono::seconds(1);

Clock::duration Seconds(double s) {
  return std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(s));
}

// A JSON error body in the API's shape ({"error": {"code", "message"}}) for the answers the
// transport gives itself (malformed requests, limits, a busy server). Messages are ours (ASCII).
std::string ErrorBody(const char* code, const std::string& message) {
  std::string escaped;
  for (char c : message) {
    if (c == '"' || c == '\\') escaped.push_back('\\');
    if (static_cast<unsigned char>(c) < 0x20) continue;
    escaped.push_back(c);
  }
  return std::string("{\"error\":{\"code\":\"") + code + "\",\"message\":\"" + escaped + "\"}}";
}

Response ErrorResponse(int status, const char* code, const std::string& message) {
  Response r;
  r.status = status;
  r.content_type = "application/json";
  r.body = ErrorBody(code, message);
  return r;
}

// --- Worker pool: runs handlers and stream pieces off the I/O threads. ---

class WorkerPool {
 public:
  WorkerPool(int threads, size_t max_queued) : max_queued_(max_queued) {
    for (int i = 0; i < std::max(1, threads); ++i) threads_.emplace_back([this] { Run(); });
  }
  ~WorkerPool() { Stop(); }

  // False when the queue is full or the pool stopping (the caller answers 503).
  bool Post(std::function<void()> job) {
    {
      std::lock_guard lock(mutex_);
      if (stopping_ || queue_.size() >= max_queued_) return false;
      queue_.push_back(std::move(job));
    }
    wake_.notify_one();
    return true;
  }

  size_t queued() const {
    std::lock_guard lock(mutex_);
    return queue_.size();
  }

  // Runs what is queued, then joins.
  void Stop() {
    {
      std::lock_guard lock(mutex_);
      stopping_ = true;
    }
    wake_.notify_all();
    for (std::thread& t : threads_) {
      if (t.joinable()) t.join();
    }
  }

 private:
  void Run() {
    while (true) {
      std::function<void()> job;
      {
        std::unique_lock lock(mutex_);
        wake_.wait(lock, [&] { return stopping_ || !queue_.empty(); });
        if (queue_.empty()) return;
        job = std::move(queue_.front());
        queue_.pop_front();
      }
      job();
    }
  }

  const size_t max_queued_;
  mutable std::mutex mutex_;
  std::condition_variable wake_;
  std::deque<std::function<void()>> queue_;  // guarded by mutex_
  bool stopping_ = false;                    // guarded by mutex_
  std::vector<std::thread> threads_;
};

struct AtomicStats {
  std::atomic<uint64_t> streams_open{0};
  std::atomic<uint64_t> accepted_total{0};
  std::atomic<uint64_t> rejected_per_address_total{0};
  std::atomic<uint64_t> rejected_full_total{0};
  std::atomic<uint64_t> evicted_unauthenticated_total{0};
  std::atomic<uint64_t> header_timeouts_total{0};
  std::atomic<uint64_t> body_timeouts_total{0};
  std::atomic<uint64_t> write_timeouts_total{0};
  std::atomic<uint64_t> busy_rejections_total{0};
};

class ConnectionBase {
 public:
  virtual ~ConnectionBase() = default;
  // Closes the connection from any thread (its own strand does the work).
  virtual void Close() = 0;
};

// Every open connection with what the admission limits need.
class Registry {
 public:
  enum class Verdict { kAdmitted, kPerAddress, kFull };
  struct Admission {
    Verdict verdict = Verdict::kAdmitted;
    uint64_t id = 0;
    std::shared_ptr<ConnectionBase> victim;  // to be closed for the newcomer
  };

  Registry(size_t max_connections, size_t max_per_address, size_t max_unauthenticated)
      : max_connections_(max_connections), max_per_address_(max_per_address), max_unauthenticated_(max_unauthenticated) {}

  Admission Admit(const std::string& address) {
    std::lock_guard lock(mutex_);
    Admission out;
    if (per_address_[address] >= max_per_address_) {
      out.verdict = Verdict::kPerAddress;
      return out;
    }
    if (entries_.size() >= max_connections_ || unauthenticated_ >= max_unauthenticated_) {
      // The oldest idle connection that never authenticated makes room.
      for (auto it = entries_.begin(); it != entries_.end(); ++it) {
        if (it->second.authenticated || it->second.busy) continue;
        std::shared_ptr<ConnectionBase> victim = it->second.connection.lock();
        if (victim == nullptr) continue;
        out.victim = std::move(victim);
        EraseLocked(it);
        break;
      }
      if (out.victim == nullptr) {
        out.verdict = Verdict::kFull;
        return out;
      }
    }
    out.id = next_id_++;
    entries_.emplace(out.id, Entry{address, false, false, {}});
    ++per_address_[address];
    ++unauthenticated_;
    return out;
  }

  void Attach(uint64_t id, std::weak_ptr<ConnectionBase> connection) {
    std::lock_guard lock(mutex_);
    if (auto it = entries_.find(id); it != entries_.end()) it->second.connection = std::move(connection);
  }
  void SetAuthenticated(uint64_t id) {
    std::lock_guard lock(mutex_);
    auto it = entries_.find(id);
    if (it == entries_.end() || it->second.authenticated) return;
    it->second.authenticated = true;
    --unauthenticated_;
  }
  void SetBusy(uint64_t id, bool busy) {
    std::lock_guard lock(mutex_);
    if (auto it = entries_.find(id); it != entries_.end()) it->second.busy = busy;
  }
  void Remove(uint64_t id) {
    std::lock_guard lock(mutex_);
    if (auto it = entries_.find(id); it != entries_.end()) EraseLocked(it);
  }
  std::vector<std::shared_ptr<ConnectionBase>> All() const {
    std::lock_guard lock(mutex_);
    std::vector<std::shared_ptr<ConnectionBase>> out;
    for (const auto& [id, entry] : entries_) {
      if (auto c = entry.connection.lock()) out.push_back(std::move(c));
    }
    return out;
  }
  // Connections not answering a request right now.
  std::vector<std::shared_ptr<ConnectionBase>> Idle() const {
    std::lock_guard lock(mutex_);
    std::vector<std::shared_ptr<ConnectionBase>> out;
    for (const auto& [id, entry] : entries_) {
      if (entry.busy) continue;
      if (auto c = entry.connection.lock()) out.push_back(std::move(c));
    }
    return out;
  }
  size_t BusyCount() const {
    std::lock_guard lock(mutex_);
    return static_cast<size_t>(std::count_if(entries_.begin(), entries_.end(), [](const auto& e) { return e.second.busy; }));
  }
  std::pair<size_t, size_t> Counts() const {  // (open, unauthenticated)
    std::lock_guard lock(mutex_);
    return {entries_.size(), unauthenticated_};
  }

 private:
  struct Entry {
    std::string address;
    bool authenticated = false;
    bool busy = false;  // a request is being answered (not evictable)
    std::weak_ptr<ConnectionBase> connection;
  };
  void EraseLocked(std::map<uint64_t, Entry>::iterator it) {
    if (!it->second.authenticated) --unauthenticated_;
    if (auto a = per_address_.find(it->second.address); a != per_address_.end() && --a->second == 0) {
      per_address_.erase(a);
    }
    entries_.erase(it);
  }

  const size_t max_connections_, max_per_address_, max_unauthenticated_;
  mutable std::mutex mutex_;
  std::map<uint64_t, Entry> entries_;  // by id, i.e. in accept order; guarded by mutex_
  std::unordered_map<std::string, size_t> per_address_;
  size_t unauthenticated_ = 0;
  uint64_t next_id_ = 1;
};

// What every connection shares.
struct Shared {
  ServerOptions options;
  const Router* router = nullptr;
  WorkerPool* pool = nullptr;
  Registry* registry = nullptr;
  AtomicStats* stats = nullptr;
};

bool IsParseError(const beast::error_code& ec) { return ec.category() == bhttp::make_error_code(bhttp::error::bad_target).category(); }

// One connection: reads requests, has them answered, writes the answers; for a streamed body
// produces and writes its pieces one at a time. Everything runs on the connection's strand but
// Produce and the handlers (worker pool) and Close (any thread, posted).
template <class Stream>
class Connection final : public ConnectionBase, public std::enable_shared_from_this<Connection<Stream>> {
 public:
  template <class... StreamArgs>
  Connection(const Shared& shared, uint64_t id, std::string address, StreamArgs&&... stream_args)
      : shared_(shared),
        id_(id),
        address_(std::move(address)),
        stream_(std::forward<StreamArgs>(stream_args)...),
        keep_alive_timer_(stream_.get_executor()),
        write_watchdog_(stream_.get_executor()),
        retry_timer_(stream_.get_executor()) {}

  void Run() {
    if constexpr (std::is_same_v<Stream, beast::tcp_stream>) {
      ReadHeader();
    } else {
      beast::get_lowest_layer(stream_).expires_after(Seconds(shared_.options.header_timeout_s));
      stream_.async_handshake(ssl::stream_base::server, [self = this->shared_from_this()](beast::error_code ec) {
        if (ec) {
          if (ec == beast::error::timeout) self->shared_.stats->header_timeouts_total.fetch_add(1);
          return self->DoClose();
        }
        self->ReadHeader();
      });
    }
  }

  void Close() override {
    net::post(stream_.get_executor(), [self = this->shared_from_this()] { self->DoClose(); });
  }

 private:
  auto& Lowest() { return beast::get_lowest_layer(stream_); }

  void ReadHeader() {
    if (closed_) return;
    parser_.emplace();
    parser_->header_limit(static_cast<uint32_t>(std::min<size_t>(shared_.options.max_header_bytes, UINT32_MAX)));
    parser_->body_limit(shared_.options.max_body_bytes);
    Lowest().expires_after(Seconds(first_request_ ? shared_.options.header_timeout_s : shared_.options.keep_alive_timeout_s));
    bhttp::async_read_header(stream_, buffer_, *parser_,
                             [self = this->shared_from_this()](beast::error_code ec, size_t) { self->OnHeader(ec); });
  }

  void OnHeader(beast::error_code ec) {
    if (closed_) return;
    if (ec) {
      if (ec == beast::error::timeout) shared_.stats->header_timeouts_total.fetch_add(1);
      if (ec == bhttp::error::header_limit) {
        return SendTransportError(431, "INVALID_ARGUMENT",
                                  "header: larger than " + std::to_string(shared_.options.max_header_bytes) + " bytes");
      }
      // The parser checks an announced Content-Length against the limit with the header.
      if (ec == bhttp::error::body_limit) {
        return SendTransportError(413, "RESOURCE_EXHAUSTED",
                                  "body: exceeds the limit of " + std::to_string(shared_.options.max_body_bytes) +
                                      " bytes (http.max_body_bytes)");
      }
      if (IsParseError(ec) && ec != bhttp::error::end_of_stream && ec != bhttp::error::partial_message) {
        return SendTransportError(400, "INVALID_ARGUMENT", "request: malformed HTTP (" + ec.message() + ")");
      }
      return DoClose();
    }
    shared_.registry->SetBusy(id_, true);
    if (const auto length = parser_->content_length(); length && *length > shared_.options.max_body_bytes) {
      return SendTransportError(413, "RESOURCE_EXHAUSTED",
                                "body: " + std::to_string(*length) + " bytes exceed the limit of " +
                                    std::to_string(shared_.options.max_body_bytes) + " (http.max_body_bytes)");
    }
    if (parser_->is_done()) return Dispatch();
    const auto& header = parser_->get();
    if (auto expect = header.find(bhttp::field::expect);
        expect != header.end() && beast::iequals(expect->value(), "100-continue")) {
      continue_.emplace(bhttp::status::continue_, header.version());
      Lowest().expires_after(Seconds(shared_.options.write_timeout_s));
      return bhttp::async_write(stream_, *continue_, [self = this->shared_from_this()](beast::error_code wec, size_t) {
        self->continue_.reset();
        if (wec) return self->DoClose();
        self->ReadBody();
      });
    }
    ReadBody();
  }

  void ReadBody() {
    Lowest().expires_after(Seconds(shared_.options.body_timeout_s));
    bhttp::async_read(stream_, buffer_, *parser_, [self = this->shared_from_this()](beast::error_code ec, size_t) {
      if (self->closed_) return;
      if (ec) {
        spdlog::debug("http: body read ended: {}", ec.message());
        if (ec == beast::error::timeout) self->shared_.stats->body_timeouts_total.fetch_add(1);
        if (ec == bhttp::error::body_limit) {
          return self->SendTransportError(413, "RESOURCE_EXHAUSTED",
                                          "body: exceeds the limit of " + std::to_string(self->shared_.options.max_body_bytes) +
                                              " bytes (http.max_body_bytes)");
        }
        if (IsParseError(ec) && ec != bhttp::error::end_of_stream && ec != bhttp::error::partial_message) {
          return self->SendTransportError(400, "INVALID_ARGUMENT", "request: malformed HTTP body (" + ec.message() + ")");
        }
        return self->DoClose();
      }
      self->Dispatch();
    });
  }

  void Dispatch() {
    Lowest().expires_never();
    bhttp::request<bhttp::string_body> message = parser_->release();
    parser_.reset();
    keep_alive_ = message.keep_alive();
    Request request;
    request.method = std::string(message.method_string());
    request.target = std::string(message.target());
    for (const auto& field : message) request.headers.Add(std::string(field.name_string()), std::string(field.value()));
    request.body = std::move(message.body());
    request.remote_address = address_;
    StatusOr<ParsedTarget> target = ParseTarget(request.target);
    if (!target.ok()) return SendTransportError(400, "INVALID_ARGUMENT", target.status().message());
    request.path = std::move(target->path);
    request.params = std::move(target->params);
    Router::Match match = shared_.router->Find(request.method, target->raw_path);
    if (match.handler == nullptr) {
      return SendTransportError(404, "NOT_FOUND", "path: no such resource: " + request.method + " " + request.path);
    }
    request.path_params = std::move(match.path_params);
    if (match.run_inline) return Send(Invoke(*match.handler, request));
    auto self = this->shared_from_this();
    const bool queued = shared_.pool->Post([self, handler = match.handler, request = std::move(request)]() mutable {
      Response response = Invoke(*handler, request);
      net::post(self->stream_.get_executor(),
                [self, response = std::move(response)]() mutable { self->Send(std::move(response)); });
    });
    if (!queued) {
      shared_.stats->busy_rejections_total.fetch_add(1);
      SendTransportError(503, "UNAVAILABLE", "server busy: every HTTP worker is busy, try again");
    }
  }

  static Response Invoke(const Handler& handler, const Request& request) {
    try {
      return handler(request);
    } catch (const std::exception& e) {
      spdlog::error("http: {} {} failed: {}", request.method, request.path, e.what());
    } catch (...) {
      spdlog::error("http: {} {} failed", request.method, request.path);
    }
    return ErrorResponse(500, "INTERNAL", "internal error answering the request");
  }

  void SendTransportError(int status, const char* code, const std::string& message) {
    keep_alive_ = false;  // the request's rest may still be on the wire
    Send(ErrorResponse(status, code, message));
  }

  template <class Message>
  void SetHeaders(Message& message, const Response& response) {
    message.set(bhttp::field::server, "mapserver");
    message.set(bhttp::field::content_type, response.content_type);
    for (const auto& [name, value] : response.headers) message.insert(name, value);
    message.keep_alive(keep_alive_);
  }

  void Send(Response response) {
    if (closed_) {
      if (response.stream) response.stream->Stop();
      return;
    }
    if (response.authenticated) shared_.registry->SetAuthenticated(id_);
    if (response.stream) return StartStream(std::move(response));
    response_.emplace(static_cast<bhttp::status>(response.status), 11);
    SetHeaders(*response_, response);
    response_->body() = std::move(response.body);
    response_->prepare_payload();
    Lowest().expires_after(Seconds(shared_.options.write_timeout_s));
    bhttp::async_write(stream_, *response_, [self = this->shared_from_this()](beast::error_code ec, size_t) {
      self->response_.reset();
      if (ec == beast::error::timeout) self->shared_.stats->write_timeouts_total.fetch_add(1);
      if (ec) return self->DoClose();
      self->AfterAnswer();
    });
  }

  void AfterAnswer() {
    if (closed_) return;
    if (!keep_alive_) return LingerThenClose();
    shared_.registry->SetBusy(id_, false);
    first_request_ = false;
    ReadHeader();
  }

  // --- Streamed bodies ---

  void StartStream(Response response) {
    body_ = std::move(response.stream);
    shared_.stats->streams_open.fetch_add(1);
    stream_counted_ = true;
    Lowest().expires_never();  // the watchdog bounds each write from here on
    head_.emplace(static_cast<bhttp::status>(response.status), 11);
    SetHeaders(*head_, response);
    head_->chunked(true);
    head_serializer_.emplace(*head_);
    writing_ = true;
    ArmWatchdog();
    bhttp::async_write_header(stream_, *head_serializer_, [self = this->shared_from_this()](beast::error_code ec, size_t) {
      self->writing_ = false;
      self->write_watchdog_.cancel();
      // Closed meanwhile (its close ran before this completion): nothing more to do.
      if (ec || self->closed_) return self->DoClose();
      self->last_write_ = Clock::now();
      self->ArmKeepAlive();
      std::weak_ptr<Connection> weak = self;
      self->body_->Start([weak, executor = self->stream_.get_executor()] {
        net::post(executor, [weak] {
          if (auto connection = weak.lock()) connection->OnWake();
        });
      });
      self->Pull();
    });
  }

  void OnWake() {
    if (closed_ || body_ == nullptr) return;
    wake_pending_ = true;
    if (!producing_ && !writing_ && waiting_) Pull();
  }

  void Pull() {
    if (closed_ || body_ == nullptr) return;
    if (producing_ || writing_) {
      wake_pending_ = true;
      return;
    }
    producing_ = true;
    waiting_ = false;
    wake_pending_ = false;
    auto self = this->shared_from_this();
    const size_t piece = shared_.options.stream_piece_bytes;
    const bool queued = shared_.pool->Post([self, body = body_, piece] {
      std::string out;
      StreamBody::Next next = StreamBody::Next::kEnd;
      try {
        next = body->Produce(&out, piece);
      } catch (const std::exception& e) {
        spdlog::error("http: stream body failed: {}", e.what());
      }
      net::post(self->stream_.get_executor(),
                [self, out = std::move(out), next]() mutable { self->OnProduced(std::move(out), next); });
    });
    if (!queued) {
      // Every worker is busy: try again shortly rather than dropping the stream.
      producing_ = false;
      retry_timer_.expires_after(std::chrono::milliseconds(50));
      retry_timer_.async_wait([self](beast::error_code ec) {
        if (!ec) self->Pull();
      });
    }
  }

  void OnProduced(std::string piece, StreamBody::Next next) {
    producing_ = false;
    if (closed_) return;
    next_ = next;
    if (next == StreamBody::Next::kWait && !peer_watch_) StartPeerWatch();
    if (piece.empty()) return AfterPiece();
    WriteChunk(std::move(piece), /*is_piece=*/true);
  }

  void AfterPiece() {
    if (closed_) return;
    switch (next_) {
      case StreamBody::Next::kMore:
        return Pull();
      case StreamBody::Next::kWait:
        waiting_ = true;
        if (wake_pending_) Pull();
        return;
      case StreamBody::Next::kEnd:
        return EndStream();
    }
  }

  void WriteChunk(std::string data, bool is_piece) {
    char size[24];
    std::snprintf(size, sizeof(size), "%zx\r\n", data.size());
    chunk_ = size;
    chunk_ += data;
    chunk_ += "\r\n";
    WriteRaw(is_piece ? After::kPiece : After::kKeepAlive);
  }

  enum class After { kPiece, kKeepAlive, kEnd };

  void WriteRaw(After after) {
    writing_ = true;
    ArmWatchdog();
    net::async_write(stream_, net::buffer(chunk_), [self = this->shared_from_this(), after](beast::error_code ec, size_t) {
      self->writing_ = false;
      self->write_watchdog_.cancel();
      if (ec || self->closed_) return self->DoClose();
      self->last_write_ = Clock::now();
      switch (after) {
        case After::kPiece:
          return self->AfterPiece();
        case After::kKeepAlive:
          // Each keep-alive also asks the body again: it finds changes nobody announced.
          if (self->waiting_) self->Pull();
          return;
        case After::kEnd:
          return self->AfterStreamEnd();
      }
    });
  }

  void EndStream() {
    if (body_ != nullptr) body_->Stop();
    body_.reset();
    keep_alive_timer_.cancel();
    chunk_ = "0\r\n\r\n";
    WriteRaw(After::kEnd);
  }

  void AfterStreamEnd() {
    if (stream_counted_) {
      shared_.stats->streams_open.fetch_sub(1);
      stream_counted_ = false;
    }
    head_serializer_.reset();
    head_.reset();
    // A stream that waited for events had a read pending to notice a gone client; that read
    // would eat the next request, so such a connection ends with its stream.
    if (peer_watch_) return DoClose();
    AfterAnswer();
  }

  // An event stream's client sends nothing more; a read that completes means it went.
  void StartPeerWatch() {
    peer_watch_ = true;
    stream_.async_read_some(net::buffer(peer_bytes_), [self = this->shared_from_this()](beast::error_code ec, size_t) {
      if (ec) return self->DoClose();
      if (!self->closed_) {
        self->peer_watch_ = false;
        self->StartPeerWatch();
      }
    });
  }

  void ArmKeepAlive() {
    if (body_ == nullptr || body_->KeepAlive().empty()) return;
    keep_alive_timer_.expires_after(Seconds(body_->keep_alive_s()));
    keep_alive_timer_.async_wait([self = this->shared_from_this()](beast::error_code ec) {
      if (ec || self->closed_ || self->body_ == nullptr) return;
      const bool silent = Clock::now() - self->last_write_ >= Seconds(self->body_->keep_alive_s() * 0.99);
      if (!self->writing_ && !self->producing_) {
        if (silent) {
          self->WriteChunk(self->body_->KeepAlive(), /*is_piece=*/false);
        } else if (self->waiting_) {
          self->Pull();
        }
      }
      self->ArmKeepAlive();
    });
  }

  void ArmWatchdog() {
    write_watchdog_.expires_after(Seconds(shared_.options.write_timeout_s));
    write_watchdog_.async_wait([self = this->shared_from_this()](beast::error_code ec) {
      if (ec || !self->writing_) return;
      self->shared_.stats->write_timeouts_total.fetch_add(1);
      self->DoClose();
    });
  }

  // Ends a connection after its last answer without resetting it: the client may still be
  // sending a body we refused (413) and would otherwise lose the answer to a reset. Sends FIN,
  // then reads and drops what still comes for at most a second.
  void LingerThenClose() {
    beast::error_code ignored;
    Lowest().socket().shutdown(tcp::socket::shutdown_send, ignored);
    Lowest().expires_after(std::chrono::seconds(1));
    DrainPeer();
  }

  void DrainPeer() {
    Lowest().async_read_some(net::buffer(peer_bytes_), [self = this->shared_from_this()](beast::error_code ec, size_t) {
      if (ec || self->closed_) return self->DoClose();
      self->DrainPeer();
    });
  }

  void DoClose() {
    if (closed_) return;
    closed_ = true;
    if (body_ != nullptr) {
      body_->Stop();
      body_.reset();
    }
    if (stream_counted_) {
      shared_.stats->streams_open.fetch_sub(1);
      stream_counted_ = false;
    }
    keep_alive_timer_.cancel();
    write_watchdog_.cancel();
    retry_timer_.cancel();
    beast::error_code ignored;
    Lowest().socket().shutdown(tcp::socket::shutdown_both, ignored);
    Lowest().close();
    shared_.registry->Remove(id_);
  }

  const Shared& shared_;
  const uint64_t id_;
  const std::string address_;
  Stream stream_;
  beast::flat_buffer buffer_;
  std::optional<bhttp::request_parser<bhttp::string_body>> parser_;
  std::optional<bhttp::response<bhttp::empty_body>> continue_;
  std::optional<bhttp::response<bhttp::string_body>> response_;
  bool first_request_ = true;
  bool keep_alive_ = true;
  bool closed_ = false;

  // Streamed body state.
  std::shared_ptr<StreamBody> body_;
  std::optional<bhttp::response<bhttp::empty_body>> head_;
  std::optional<bhttp::response_serializer<bhttp::empty_body>> head_serializer_;
  std::string chunk_;
  StreamBody::Next next_ = StreamBody::Next::kMore;
  bool writing_ = false, producing_ = false, waiting_ = false, wake_pending_ = false;
  bool peer_watch_ = false, stream_counted_ = false;
  Clock::time_point last_write_ = Clock::now();
  std::array<char, 512> peer_bytes_{};
  net::steady_timer keep_alive_timer_;
  net::steady_timer write_watchdog_;
  net::steady_timer retry_timer_;
};

// A connection refused at accept: plain HTTP gets a short 503 (best effort, never blocking).
void Refuse(tcp::socket& socket, bool plain, const std::string& reason) {
  if (plain) {
    const std::string body = ErrorBody("UNAVAILABLE", reason);
    const std::string text = "HTTP/1.1 503 Service Unavailable\r\nContent-Type: application/json\r\nConnection: close\r\n"
                             "Content-Length: " + std::to_string(body.size()) + "\r\n\r\n" + body;
    (void)::send(socket.native_handle(), text.data(), text.size(), MSG_NOSIGNAL | MSG_DONTWAIT);
  }
  beast::error_code ignored;
  socket.shutdown(tcp::socket::shutdown_both, ignored);
  socket.close(ignored);
}

}  // namespace

struct Server::Impl {
  // Declared first: destroyed last, after every object that uses it.
  net::io_context ioc;
  Shared shared;
  AtomicStats stats;
  std::unique_ptr<Registry> registry;
  std::unique_ptr<WorkerPool> pool;
  std::optional<ssl::context> tls;
  tcp::acceptor acceptor{net::make_strand(ioc)};
  std::vector<std::thread> io_threads;
  int port = 0;
  bool stopped = false;

  void Accept() {
    acceptor.async_accept(net::make_strand(ioc), [this](beast::error_code ec, tcp::socket socket) {
      if (ec) {
        if (!acceptor.is_open()) return;
        if (ec != net::error::operation_aborted) spdlog::warn("http: accept failed: {}", ec.message());
        return Accept();
      }
      stats.accepted_total.fetch_add(1);
      beast::error_code endpoint_error;
      const std::string address = socket.remote_endpoint(endpoint_error).address().to_string();
      Registry::Admission admission = registry->Admit(endpoint_error ? std::string("?") : address);
      if (admission.verdict == Registry::Verdict::kPerAddress) {
        stats.rejected_per_address_total.fetch_add(1);
        Refuse(socket, !tls, "too many connections from " + address + " (http.max_connections_per_address)");
        return Accept();
      }
      if (admission.verdict == Registry::Verdict::kFull) {
        stats.rejected_full_total.fetch_add(1);
        Refuse(socket, !tls, "too many connections (http.max_connections / http.max_unauthenticated_connections)");
        return Accept();
      }
      if (admission.victim != nullptr) {
        stats.evicted_unauthenticated_total.fetch_add(1);
        admission.victim->Close();
      }
      if (tls) {
        auto c = std::make_shared<Connection<beast::ssl_stream<beast::tcp_stream>>>(shared, admission.id, address,
                                                                                    std::move(socket), *tls);
        registry->Attach(admission.id, c);
        c->Run();
      } else {
        auto c = std::make_shared<Connection<beast::tcp_stream>>(shared, admission.id, address, std::move(socket));
        registry->Attach(admission.id, c);
        c->Run();
      }
      Accept();
    });
  }
};

Server::Server(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}

Server::~Server() { Stop(); }

StatusOr<std::unique_ptr<Server>> Server::Start(const ServerOptions& options, const Router* router) {
  auto impl = std::make_unique<Impl>();
  if (!options.tls_cert_file.empty() || !options.tls_key_file.empty()) {
    auto files = LoadTlsFiles(options.tls_cert_file, options.tls_key_file);
    if (!files.ok()) return files.status();
    impl->tls.emplace(ssl::context::tls_server);
    impl->tls->set_options(ssl::context::default_workarounds | ssl::context::no_sslv2 | ssl::context::no_sslv3 |
                           ssl::context::no_tlsv1 | ssl::context::no_tlsv1_1 | ssl::context::single_dh_use);
    beast::error_code ec;
    impl->tls->use_certificate_chain(net::buffer(files->cert_pem), ec);
    if (!ec) impl->tls->use_private_key(net::buffer(files->key_pem), ssl::context::pem, ec);
    if (ec) return FailedPreconditionError("tls.cert_file / tls.key_file: rejected by OpenSSL: " + ec.message());
  }
  impl->registry = std::make_unique<Registry>(options.max_connections, options.max_connections_per_address,
                                              options.max_unauthenticated_connections);
  impl->pool = std::make_unique<WorkerPool>(options.workers, options.max_queued_requests);
  impl->shared = Shared{options, router, impl->pool.get(), impl->registry.get(), &impl->stats};

  const std::string where = (options.listen_address.find(':') != std::string::npos ? "[" + options.listen_address + "]"
                                                                                     : options.listen_address) +
                            ":" + std::to_string(options.port);
  beast::error_code ec;
  const net::ip::address address = net::ip::make_address(options.listen_address, ec);
  if (ec) return InvalidArgumentError("http.listen_address: not an IP address: \"" + options.listen_address + "\"");
  const tcp::endpoint endpoint(address, static_cast<unsigned short>(options.port));
  impl->acceptor.open(endpoint.protocol(), ec);
  // SO_REUSEADDR allows a quick restart; SO_REUSEPORT stays off so that a second server cannot
  // silently share the port.
  if (!ec) impl->acceptor.set_option(net::socket_base::reuse_address(true), ec);
  if (!ec) impl->acceptor.bind(endpoint, ec);
  if (!ec) impl->acceptor.listen(net::socket_base::max_listen_connections, ec);
  if (ec) return UnavailableError("http: cannot listen on " + where + ": " + ec.message());
  impl->port = impl->acceptor.local_endpoint().port();
  impl->Accept();
  for (int i = 0; i < std::max(1, options.io_threads); ++i) {
    impl->io_threads.emplace_back([raw = impl.get()] { raw->ioc.run(); });
  }
  return std::unique_ptr<Server>(new Server(std::move(impl)));
}

int Server::port() const { return impl_->port; }

ServerStats Server::stats() const {
  const AtomicStats& s = impl_->stats;
  ServerStats out;
  const auto [open, unauthenticated] = impl_->registry->Counts();
  out.connections_open = open;
  out.unauthenticated_open = unauthenticated;
  out.streams_open = s.streams_open.load();
  out.accepted_total = s.accepted_total.load();
  out.rejected_per_address_total = s.rejected_per_address_total.load();
  out.rejected_full_total = s.rejected_full_total.load();
  out.evicted_unauthenticated_total = s.evicted_unauthenticated_total.load();
  out.header_timeouts_total = s.header_timeouts_total.load();
  out.body_timeouts_total = s.body_timeouts_total.load();
  out.write_timeouts_total = s.write_timeouts_total.load();
  out.busy_rejections_total = s.busy_rejections_total.load();
  out.queued_requests = impl_->pool->queued();
  return out;
}

void Server::Stop() {
  if (impl_ == nullptr || impl_->stopped) return;
  impl_->stopped = true;
  Impl& impl = *impl_;
  net::post(impl.acceptor.get_executor(), [&impl] {
    beast::error_code ignored;
    impl.acceptor.close(ignored);
  });
  // Answers and event streams in progress get a moment to end cleanly (the owner ends its
  // streams before stopping us: they write their last chunk at their next wake), so that a
  // client sees a complete response rather than a reset; idle connections close at once.
  for (const auto& connection : impl.registry->Idle()) connection->Close();
  const auto drain_until = Clock::now() + kStopDrain;
  while (impl.registry->BusyCount() > 0 && Clock::now() < drain_until) {
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  for (const auto& connection : impl.registry->All()) connection->Close();
  // Handlers still running finish; what they post lands on closed connections.
  impl.pool->Stop();
  const auto deadline = Clock::now() + std::chrono::seconds(2);
  while (impl.registry->Counts().first > 0 && Clock::now() < deadline) {
    for (const auto& connection : impl.registry->All()) connection->Close();
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  impl.ioc.stop();
  for (std::thread& t : impl.io_threads) {
    if (t.joinable()) t.join();
  }
  // Run what is still queued (closures holding connections) so that every socket is destroyed
  // while the io_context is alive.
  impl.ioc.restart();
  impl.ioc.poll();
}

}  // namespace mapserver::http
