#include "server/api/http_static.h"

#include <filesystem>
#include <fstream>
#include <map>
#include <sstream>
#include <string_view>
#include <utility>

namespace mapserver::api {
namespace {

namespace fs = std::filesystem;

// Files above this are not served from memory (the viewer's bundle is a few hundred kB).
constexpr uintmax_t kMaxStaticFileBytes = uintmax_t{64} << 20;

std::string ContentTypeOf(const fs::path& file) {
  static const std::map<std::string, std::string, std::less<>> kTypes = {
      {".html", "text/html; charset=utf-8"}, {".js", "text/javascript; charset=utf-8"},
      {".mjs", "text/javascript; charset=utf-8"}, {".css", "text/css; charset=utf-8"},
      {".json", "application/json"}, {".map", "application/json"},
      {".png", "image/png"}, {".jpg", "image/jpeg"}, {".svg", "image/svg+xml"},
      {".ico", "image/x-icon"}, {".txt", "text/plain; charset=utf-8"},
      {".woff2", "font/woff2"}, {".wasm", "application/wasm"}};
  const auto it = kTypes.find(file.extension().string());
  return it == kTypes.end() ? "application/octet-stream" : it->second;
}

http::Response NotFound(const std::string& path) {
  http::Response response;
  response.status = 404;
  response.body = "not found: " + path + "\n";
  return response;
}

}  // namespace

void AddHealthRoutes(http::Router& router, HealthProbes probes) {
  router.Add("GET", "/healthz", [](const http::Request&) {
    http::Response response;
    response.body = "ok";
    return response;
  }, /*run_inline=*/true);
  router.Add("GET", "/readyz", [probes = std::move(probes)](const http::Request&) {
    http::Response response;
    const bool ready = probes.ready && probes.ready();
    response.status = ready ? 200 : 503;
    response.body = ready ? "ready" : "not ready";
    if (probes.detail) {
      if (const std::string detail = probes.detail(); !detail.empty()) response.body += "\n" + detail;
    }
    return response;
  }, /*run_inline=*/true);
}

http::Handler StaticFiles(std::string web_dir) {
  std::error_code error;
  fs::path root = fs::weakly_canonical(fs::path(web_dir), error);
  return [root = std::move(root), usable = !error && fs::is_directory(root, error)](const http::Request& request) {
    if (!usable || request.method != "GET") return NotFound(request.path);
    // Every segment must be a plain name: no "..", no hidden files, no empty segments.
    fs::path relative;
    size_t start = 1;
    while (start <= request.path.size()) {
      const size_t slash = request.path.find('/', start);
      const std::string_view segment =
          std::string_view(request.path).substr(start, (slash == std::string::npos ? request.path.size() : slash) - start);
      if (!segment.empty()) {
        if (segment.front() == '.' || segment.find('\0') != std::string_view::npos ||
            segment.find('\\') != std::string_view::npos) {
          return NotFound(request.path);
        }
        relative /= std::string(segment);
      }
      if (slash == std::string::npos) break;
      start = slash + 1;
    }
    fs::path file = root / relative;
    std::error_code ec;
    if (fs::is_directory(file, ec)) file /= "index.html";
    if (!fs::is_regular_file(file, ec)) return NotFound(request.path);
    const uintmax_t size = fs::file_size(file, ec);
    if (ec || size > kMaxStaticFileBytes) return NotFound(request.path);
    std::ifstream in(file, std::ios::binary);
    std::ostringstream bytes;
    bytes << in.rdbuf();
    if (!in) return NotFound(request.path);
    http::Response response;
    response.content_type = ContentTypeOf(file);
    response.body = bytes.str();
    // The viewer's page names its hashed bundles; the page itself is always asked again.
    response.SetHeader("Cache-Control", file.filename() == "index.html" ? "no-cache" : "max-age=3600");
    return response;
  };
}

}  // namespace mapserver::api
