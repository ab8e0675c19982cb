#include "server/api/auth.h"

#include <grpcpp/server_context.h>

#include <algorithm>
#include <cctype>
#include <cerrno>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "server/secrets.h"

namespace mapserver::api {
namespace {

bool MatchesAny(const std::vector<std::string>& tokens, std::string_view token) {
  bool found = false;
  for (const std::string& candidate : tokens) found = ConstantTimeEquals(candidate, token) || found;
  return found;
}

std::string AccessName(Access access) {
  switch (access) {
    case Access::kRead:
      return "read";
    case Access::kIngest:
      return "ingest";
    case Access::kAdmin:
      return "administer";
  }
  return "?";
}

}  // namespace

std::string Principal::Describe() const {
  switch (kind) {
    case Kind::kAnonymous:
      return "anonymous (auth disabled)";
    case Kind::kAdmin:
      return "the admin token";
    case Kind::kViewer:
      return "a read-only viewer token";
    case Kind::kRobot:
      return "the token of robot \"" + robot->robot_id + "\" of map \"" + robot->map_id + "\"";
  }
  return "?";
}

Authenticator::Authenticator(AuthOptions options, const MapRuntime* runtime)
    : options_(std::move(options)), runtime_(runtime) {}

StatusOr<Principal> Authenticator::Authenticate(const std::optional<std::string>& bearer_token) const {
  Principal who;
  if (!options_.enabled) return who;
  if (!bearer_token.has_value()) {
    return Status(StatusCode::kUnauthenticated,
                  "authorization: missing bearer token (send \"authorization: Bearer TOKEN\")");
  }
  const std::string& token = *bearer_token;
  if (!token.empty() && MatchesAny(options_.admin_tokens, token)) {
    who.kind = Principal::Kind::kAdmin;
    return who;
  }
  if (!token.empty() && MatchesAny(options_.viewer_tokens, token)) {
    who.kind = Principal::Kind::kViewer;
    return who;
  }
  if (runtime_ != nullptr) {
    if (std::optional<RobotRegistration> robot = runtime_->FindRobotByToken(token)) {
      who.kind = Principal::Kind::kRobot;
      who.robot = std::move(robot);
      return who;
    }
  }
  return Status(StatusCode::kUnauthenticated, "authorization: unknown or malformed bearer token");
}

bool Authenticator::MayRead(const Principal& who, std::string_view map_id) const {
  if (who.kind != Principal::Kind::kRobot || options_.robots_read_all_maps) return true;
  return who.robot->map_id == map_id;
}

Status Authenticator::Authorize(const Principal& who, Access access, std::string_view map_id,
                                std::string_view robot_id) const {
  switch (who.kind) {
    case Principal::Kind::kAnonymous:
    case Principal::Kind::kAdmin:
      return Status::Ok();
    case Principal::Kind::kViewer:
      if (access == Access::kRead) return Status::Ok();
      break;
    case Principal::Kind::kRobot:
      if (access == Access::kRead) {
        if (map_id.empty() || MayRead(who, map_id)) return Status::Ok();
        return Status(StatusCode::kPermissionDenied,
                      "authorization: " + who.Describe() + " may read only its own map, not \"" + std::string(map_id) +
                          "\" (auth.robot_tokens_read_all_maps)");
      }
      if (access == Access::kIngest && who.robot->role != RegisteredRobotRole::kViewer) {
        if (who.robot->map_id == map_id && who.robot->robot_id == robot_id) return Status::Ok();
        return Status(StatusCode::kPermissionDenied,
                      "authorization: " + who.Describe() + " may not ingest as robot \"" +
                          std::string(robot_id) + "\" of map \"" + std::string(map_id) + "\"");
      }
      break;
  }
  return Status(StatusCode::kPermissionDenied,
                "authorization: " + who.Describe() + " may not " + AccessName(access) +
                    (who.kind == Principal::Kind::kViewer ? " (read-only)" : ""));
}

StatusOr<Principal> Authenticator::Check(const std::optional<std::string>& bearer_token, Access access,
                                         std::string_view map_id, std::string_view robot_id) const {
  StatusOr<Principal> who = Authenticate(bearer_token);
  if (!who.ok()) return who.status();
  MAPSERVER_RETURN_IF_ERROR(Authorize(*who, access, map_id, robot_id));
  return who;
}

std::optional<std::string> BearerTokenOf(const std::optional<std::string>& authorization_header) {
  if (!authorization_header.has_value()) return std::nullopt;
  const std::string& value = *authorization_header;
  constexpr std::string_view kScheme = "bearer ";
  if (value.size() <= kScheme.size()) return std::string();
  for (size_t i = 0; i < kScheme.size(); ++i) {
    if (std::tolower(static_cast<unsigned char>(value[i])) != kScheme[i]) return std::string();
  }
  size_t start = kScheme.size();
  while (start < value.size() && value[start] == ' ') ++start;
  size_t end = value.size();
  while (end > start && (value[end - 1] == ' ' || value[end - 1] == '\r')) --end;
  return value.substr(start, end - start);
}

std::optional<std::string> BearerTokenOf(const grpc::ServerContextBase& context) {
  const auto& metadata = context.client_metadata();
  const auto it = metadata.find("authorization");
  if (it == metadata.end()) return std::nullopt;
  return BearerTokenOf(std::optional<std::string>(std::string(it->second.data(), it->second.size())));
}

Status CheckCall(const Authenticator* auth, const grpc::ServerContextBase& context, Access access,
                 std::string_view map_id, std::string_view robot_id) {
  return CallerOf(auth, context, access, map_id, robot_id).status();
}

StatusOr<Principal> CallerOf(const Authenticator* auth, const grpc::ServerContextBase& context, Access access,
                             std::string_view map_id, std::string_view robot_id) {
  if (auth == nullptr) return Principal{};
  return auth->Check(BearerTokenOf(context), access, map_id, robot_id);
}

bool MayRead(const Authenticator* auth, const Principal& who, std::string_view map_id) {
  return auth == nullptr || auth->MayRead(who, map_id);
}

StatusOr<std::string> LoadOrCreateTokenFile(const std::string& path) {
  std::error_code error;
  if (std::filesystem::exists(path, error)) {
    if (!std::filesystem::is_regular_file(path, error)) {
      return DataLossError(path + ": not a regular file (a token file holds one line)");
    }
    std::ifstream file(path, std::ios::binary);
    if (!file) return UnavailableError(path + ": cannot open: " + std::strerror(errno));
    std::ostringstream text;
    text << file.rdbuf();
    std::string token = text.str();
    while (!token.empty() && std::isspace(static_cast<unsigned char>(token.back()))) token.pop_back();
    if (token.size() < 16) return DataLossError(path + ": expected a token of at least 16 characters");
    return token;
  }
  const std::string token = NewSecretToken();
  MAPSERVER_RETURN_IF_ERROR(WriteFileDurably(path, token + "\n"));
  return token;
}

}  // namespace mapserver::api
