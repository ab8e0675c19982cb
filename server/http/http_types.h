// The HTTP front's own request, response and routing types, free of any server library, so that
// the API handlers (server/api/http_*.cc) can be written and tested without a socket and the
// server (http_server.h) can be swapped without touching them.
//
// A handler turns one Request into one Response. Bodies are either a string (small answers) or
// a StreamBody: a source the server pulls pieces from on a worker thread and writes as chunks,
// so that a large answer or an endless event stream never sits in memory as a whole.
// Thread-safety: value types; a StreamBody is called as its comment says.
#pragma once

#include <cstddef>
#include <functional>
#include <map>
#include <memory>
#include <optional>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "common/status.h"

namespace mapserver::http {

// Header fields as received; names compare case-insensitively.
class Headers {
 public:
  void Add(std::string name, std::string value) { entries_.emplace_back(std::move(name), std::move(value)); }
  // The first value of `name`, if any.
  std::optional<std::string> Get(std::string_view name) const;
  size_t Count(std::string_view name) const;
  const std::vector<std::pair<std::string, std::string>>& entries() const { return entries_; }

 private:
  std::vector<std::pair<std::string, std::string>> entries_;
};

// Query parameters, percent-decoded, in the order of the request.
class QueryParams {
 public:
  void Add(std::string name, std::string value) { entries_.emplace_back(std::move(name), std::move(value)); }
  bool Has(std::string_view name) const { return Count(name) > 0; }
  size_t Count(std::string_view name) const;
  // The first value of `name`, if any.
  std::optional<std::string> Get(std::string_view name) const;
  const std::vector<std::pair<std::string, std::string>>& entries() const { return entries_; }

 private:
  std::vector<std::pair<std::string, std::string>> entries_;
};

struct Request {
  std::string method;          // "GET", "POST", ...
  std::string target;          // as sent, e.g. "/api/v1/maps?x=1"
  std::string path;            // percent-decoded path of the target
  QueryParams params;
  Headers headers;
  std::string body;
  std::string remote_address;  // the client's IP address
  // The {name} segments of the matched route, percent-decoded.
  std::map<std::string, std::string, std::less<>> path_params;

  // The value of path parameter `name` ("" when the route has none of that name).
  const std::string& PathParam(std::string_view name) const;
};

// A body produced piece by piece (chunked transfer encoding). The server calls Start once from
// its I/O thread, then Produce from a worker thread, never two calls at once, each after the
// previous piece was written; Stop once when the connection goes, possibly while a Produce runs
// on another thread (implementations synchronise what the two share).
class StreamBody {
 public:
  enum class Next {
    kMore,  // call Produce again as soon as this piece is written
    kWait,  // nothing more now: call Produce again after `wake` (or keep_alive_s of silence)
    kEnd,   // the body is complete after this piece
  };
  virtual ~StreamBody() = default;
  // `wake` may be called from any thread, any number of times, even after Stop; it tells the
  // server that Produce has something to give.
  virtual void Start(std::function<void()> wake) { (void)wake; }
  // Appends the next piece (at most about max_bytes; may be empty) to `*out`.
  virtual Next Produce(std::string* out, size_t max_bytes) = 0;
  // Written after keep_alive_s() without a piece (e.g. an SSE comment); empty: none.
  virtual std::string KeepAlive() const { return {}; }
  virtual double keep_alive_s() const { return 1.0; }
  virtual void Stop() {}
};

struct Response {
  int status = 200;
  std::string content_type = "text/plain; charset=utf-8";
  std::vector<std::pair<std::string, std::string>> headers;
  std::string body;
  // When set, the body comes from it (chunked) and `body` is ignored.
  std::shared_ptr<StreamBody> stream;
  // Set by the handler when the request carried a valid token: the connection then no longer
  // counts against the server's limit of unauthenticated connections.
  bool authenticated = false;

  void SetHeader(std::string name, std::string value) { headers.emplace_back(std::move(name), std::move(value)); }
};

using Handler = std::function<Response(const Request&)>;

// Routes by method and path. Patterns are literal segments and `{name}` segments that match
// one non-empty path segment ("/api/v1/maps/{map_id}/region"); the first route added that
// matches wins. Unmatched requests go to the fallback (404 text when there is none).
// Thread-safety: built before the server starts, read-only afterwards.
class Router {
 public:
  struct Match {
    const Handler* handler = nullptr;
    // Cheap, non-blocking handlers (health probes) run on the I/O thread instead of waiting for
    // a worker behind slow queries.
    bool run_inline = false;
    std::map<std::string, std::string, std::less<>> path_params;
  };

  void Add(std::string_view method, std::string_view pattern, Handler handler, bool run_inline = false);
  void SetFallback(Handler handler) { fallback_ = std::move(handler); }
  // The route of `method` and `raw_path` (as sent: split at '/', then each segment decoded, so
  // an escaped '/' stays inside its segment), else the fallback (handler null when none).
  Match Find(std::string_view method, std::string_view raw_path) const;

 private:
  struct Route {
    std::string method;
    std::vector<std::string> segments;  // "{name}" for a parameter
    Handler handler;
    bool run_inline = false;
  };
  std::vector<Route> routes_;
  Handler fallback_;
};

// Percent-decodes `text` (%XX; with `plus_is_space` also '+' as a space, as in queries);
// nullopt for a malformed escape.
std::optional<std::string> PercentDecode(std::string_view text, bool plus_is_space);

// The decoded path and query parameters of a request target ("/a/b?x=1&y"). INVALID_ARGUMENT
// naming `path` or `query` for a malformed escape or a target that is not an absolute path.
struct ParsedTarget {
  std::string raw_path;  // as sent, for routing
  std::string path;      // decoded
  QueryParams params;
};
StatusOr<ParsedTarget> ParseTarget(std::string_view target);

// The reason phrase of a status code ("Not Found"); "Unknown" for others.
const char* ReasonPhrase(int status);

}  // namespace mapserver::http
