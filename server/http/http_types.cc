#include "server/http/http_types.h"

#include <algorithm>
#include <cctype>

namespace mapserver::http {
namespace {

bool EqualsIgnoreCase(std::string_view a, std::string_view b) {
  return a.size() == b.size() && std::equal(a.begin(), a.end(), b.begin(), [](char x, char y) {
           return std::tolower(static_cast<unsigned char>(x)) == std::tolower(static_cast<unsigned char>(y));
         });
}

int HexValue(char c) {
  if (c >= '0' && c <= '9') return c - '0';
  if (c >= 'a' && c <= 'f') return c - 'a' + 10;
  if (c >= 'A' && c <= 'F') return c - 'A' + 10;
  return -1;
}

std::vector<std::string_view> SplitPath(std::string_view path) {
  std::vector<std::string_view> segments;
  size_t start = path.empty() || path.front() != '/' ? 0 : 1;
  while (start <= path.size()) {
    const size_t slash = path.find('/', start);
    const size_t end = slash == std::string_view::npos ? path.size() : slash;
    segments.push_back(path.substr(start, end - start));
    if (slash == std::string_view::npos) break;
    start = slash + 1;
  }
  return segments;
}

}  // namespace

std::optional<std::string> Headers::Get(std::string_view name) const {
  for (const auto& [key, value] : entries_) {
    if (EqualsIgnoreCase(key, name)) return value;
  }
  return std::nullopt;
}

size_t Headers::Count(std::string_view name) const {
  return static_cast<size_t>(std::count_if(entries_.begin(), entries_.end(),
                                           [&](const auto& entry) { return EqualsIgnoreCase(entry.first, name); }));
}

size_t QueryParams::Count(std::string_view name) const {
  return static_cast<size_t>(
      std::count_if(entries_.begin(), entries_.end(), [&](const auto& entry) { return entry.first == name; }));
}

std::optional<std::string> QueryParams::Get(std::string_view name) const {
  for (const auto& [key, value] : entries_) {
    if (key == name) return value;
  }
  return std::nullopt;
}

const std::string& Request::PathParam(std::string_view name) const {
  static const std::string kEmpty;
  const auto it = path_params.find(name);
  return it == path_params.end() ? kEmpty : it->second;
}

void Router::Add(std::string_view method, std::string_view pattern, Handler handler, bool run_inline) {
  Route route;
  route.method = std::string(method);
  for (std::string_view segment : SplitPath(pattern)) route.segments.emplace_back(segment);
  route.handler = std::move(handler);
  route.run_inline = run_inline;
  routes_.push_back(std::move(route));
}

Router::Match Router::Find(std::string_view method, std::string_view raw_path) const {
  // Split before decoding: an escaped '/' (%2F) stays inside its segment.
  std::vector<std::string> segments;
  for (std::string_view raw : SplitPath(raw_path)) {
    std::optional<std::string> decoded = PercentDecode(raw, false);
    segments.push_back(decoded ? std::move(*decoded) : std::string(raw));
  }
  for (const Route& route : routes_) {
    if (route.method != method || route.segments.size() != segments.size()) continue;
    Match match;
    bool matched = true;
    for (size_t i = 0; i < segments.size() && matched; ++i) {
      const std::string& want = route.segments[i];
      if (want.size() > 2 && want.front() == '{' && want.back() == '}') {
        if (segments[i].empty()) matched = false;
        else match.path_params.emplace(want.substr(1, want.size() - 2), segments[i]);
      } else {
        matched = want == segments[i];
      }
    }
    if (!matched) continue;
    match.handler = &route.handler;
    match.run_inline = route.run_inline;
    return match;
  }
  Match fallback;
  if (fallback_) fallback.handler = &fallback_;
  return fallback;
}

std::optional<std::string> PercentDecode(std::string_view text, bool plus_is_space) {
  std::string out;
  out.reserve(text.size());
  for (size_t i = 0; i < text.size(); ++i) {
    const char c = text[i];
    if (c == '%') {
      if (i + 2 >= text.size()) return std::nullopt;
      const int hi = HexValue(text[i + 1]), lo = HexValue(text[i + 2]);
      if (hi < 0 || lo < 0) return std::nullopt;
      out.push_back(static_cast<char>(hi * 16 + lo));
      i += 2;
    } else if (c == '+' && plus_is_space) {
      out.push_back(' ');
    } else {
      out.push_back(c);
    }
  }
  return out;
}

StatusOr<ParsedTarget> ParseTarget(std::string_view target) {
  if (target.empty() || target.front() != '/') {
    return InvalidArgumentError("path: the request target must be an absolute path");
  }
  const size_t question = target.find('?');
  const std::string_view raw_path = target.substr(0, question);
  ParsedTarget out;
  const std::optional<std::string> path = PercentDecode(raw_path, false);
  if (!path) return InvalidArgumentError("path: malformed percent escape");
  out.raw_path = std::string(raw_path);
  out.path = *path;
  if (question == std::string_view::npos) return out;
  std::string_view query = target.substr(question + 1);
  // A fragment is never sent by a conforming client; ignore one.
  if (const size_t hash = query.find('#'); hash != std::string_view::npos) query = query.substr(0, hash);
  size_t start = 0;
  while (start <= query.size()) {
    const size_t amp = query.find('&', start);
    const std::string_view pair = query.substr(start, (amp == std::string_view::npos ? query.size() : amp) - start);
    if (!pair.empty()) {
      const size_t equals = pair.find('=');
      const std::optional<std::string> name = PercentDecode(pair.substr(0, equals), true);
      const std::optional<std::string> value =
          equals == std::string_view::npos ? std::optional<std::string>("") : PercentDecode(pair.substr(equals + 1), true);
      if (!name || !value) return InvalidArgumentError("query: malformed percent escape in \"" + std::string(pair) + "\"");
      out.params.Add(*name, *value);
    }
    if (amp == std::string_view::npos) break;
    start = amp + 1;
  }
  return out;
}

const char* ReasonPhrase(int status) {
  switch (status) {
    case 100: return "Continue";
    case 200: return "OK";
    case 201: return "Created";
    case 204: return "No Content";
    case 304: return "Not Modified";
    case 400: return "Bad Request";
    case 401: return "Unauthorized";
    case 403: return "Forbidden";
    case 404: return "Not Found";
    case 405: return "Method Not Allowed";
    case 408: return "Request Timeout";
    case 409: return "Conflict";
    case 413: return "Payload Too Large";
    case 414: return "URI Too Long";
    case 422: return "Unprocessable Entity";
    case 429: return "Too Many Requests";
    case 431: return "Request Header Fields Too Large";
    case 500: return "Internal Server Error";
    case 501: return "Not Implemented";
    case 503: return "Service Unavailable";
    case 504: return "Gateway Timeout";
    default: return "Unknown";
  }
}

}  // namespace mapserver::http
