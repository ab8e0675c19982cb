// Who may call what: bearer tokens on gRPC (metadata `authorization: Bearer TOKEN`) and HTTP
// (the Authorization header, or `access_token=` in the query for browsers' EventSource, which
// cannot set headers).
//
// Principals and what they may do:
//   admin   (auth.admin_token or <data_dir>/admin.token)   everything, incl. AdminService and
//                                                          ingest as any registered robot
//   viewer  (auth.viewer_tokens, <data_dir>/viewer.token)  queries only (read)
//   robot   (the token RegisterRobot returned)             ingest as itself (role mapper or
//                                                          localize-only) into its map, and read
//                                                          its own map only (every map with
//                                                          auth.robot_tokens_read_all_maps);
//                                                          a robot registered as viewer: read only
// A missing or unknown token is UNAUTHENTICATED ("authorization: ..."); a known token that may not
// do the call is PERMISSION_DENIED naming what it tried. With auth.enabled = false every call is
// allowed (closed test rigs).
// Thread-safety: immutable after construction; robot tokens are read from the runtime per call.
#pragma once

#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "common/status.h"
#include "server/map_runtime.h"

namespace grpc {
class ServerContextBase;
}  // namespace grpc

namespace mapserver::api {

enum class Access {
  kRead,    // queries: regions, costmaps, changes, poses, routes, map and robot lists
  kIngest,  // streaming frames as a robot
  kAdmin,   // creating/deleting maps, registering robots
};

struct Principal {
  enum class Kind { kAnonymous, kAdmin, kViewer, kRobot };
  Kind kind = Kind::kAnonymous;
  // For kRobot: its registration.
  std::optional<RobotRegistration> robot;
  // "admin", "viewer", "robot \"r1\" of map \"m\"", "anonymous (auth disabled)".
  std::string Describe() const;
};

struct AuthOptions {
  bool enabled = true;
  std::vector<std::string> admin_tokens;
  std::vector<std::string> viewer_tokens;
  // Robot tokens may read other maps than their own (auth.robot_tokens_read_all_maps).
  bool robots_read_all_maps = false;
};

class Authenticator {
 public:
  // `runtime` (robot tokens) must outlive the authenticator; may be null (no robot tokens).
  Authenticator(AuthOptions options, const MapRuntime* runtime);

  bool enabled() const { return options_.enabled; }

  // The principal of `bearer_token` (the token alone, without "Bearer "); std::nullopt when no
  // token was sent. UNAUTHENTICATED naming `authorization` for a missing or unknown token.
  StatusOr<Principal> Authenticate(const std::optional<std::string>& bearer_token) const;

  // OK when `who` may do `access`; for kIngest `map_id`/`robot_id` name the stream's robot, for
  // kRead `map_id` the map read ("" for calls not about one map: their answers are filtered with
  // MayRead). PERMISSION_DENIED naming the principal and the access otherwise.
  Status Authorize(const Principal& who, Access access, std::string_view map_id = "",
                   std::string_view robot_id = "") const;
  // Whether `who` may read map `map_id` (lists show only those).
  bool MayRead(const Principal& who, std::string_view map_id) const;

  // Authenticate + Authorize.
  StatusOr<Principal> Check(const std::optional<std::string>& bearer_token, Access access,
                            std::string_view map_id = "", std::string_view robot_id = "") const;

 private:
  AuthOptions options_;
  const MapRuntime* runtime_;
};

// The token of an `Authorization` header value: "Bearer TOKEN" (scheme case-insensitive).
// std::nullopt for an absent header; INVALID_ARGUMENT-free: a malformed header yields the
// empty string, which no token matches (so it is UNAUTHENTICATED, not a parse error).
std::optional<std::string> BearerTokenOf(const std::optional<std::string>& authorization_header);

// The bearer token of a gRPC call's `authorization` metadata.
std::optional<std::string> BearerTokenOf(const grpc::ServerContextBase& context);

// Check() on a gRPC call: OK when allowed. `auth` null allows every call.
Status CheckCall(const Authenticator* auth, const grpc::ServerContextBase& context, Access access,
                 std::string_view map_id = "", std::string_view robot_id = "");
// The same, with the caller (anonymous when `auth` is null) for calls that filter by it.
StatusOr<Principal> CallerOf(const Authenticator* auth, const grpc::ServerContextBase& context, Access access,
                             std::string_view map_id = "", std::string_view robot_id = "");
// MayRead with a null `auth` (everything readable).
bool MayRead(const Authenticator* auth, const Principal& who, std::string_view map_id);

// The token in `path`, or a new one (NewSecretToken) written there with mode 0600 when the
// file does not exist. UNAVAILABLE / DATA_LOSS naming the file.
StatusOr<std::string> LoadOrCreateTokenFile(const std::string& path);

}  // namespace mapserver::api
