// The robots registered on the server's maps and their bearer tokens, kept in
// `<data_dir>/robots.json` (written to a temporary file, fsynced, renamed; mode 0600).
//
// Tokens at rest: the file holds, per robot, a random 16-byte salt and SHA-256(salt || token),
// never the token. A token is shown once, when it is made (Register, Rotate); a backup or a copy
// of the data folder gives away none. New tokens are 256 random bits from OpenSSL's generator
// ("ms1_" + 64 hex digits). Files written before this (with raw "token" fields) are migrated at
// Open: hashed, rewritten, the raw tokens gone; the robots keep working with their tokens.
// FindByToken hashes the presented token with each robot's salt and compares in constant time.
//
// Every change of a robot (register, rotate, revoke) bumps its generation; an ingest session
// started at one generation ends when it changes (EndSessions).
// Thread-safety: every method may be called concurrently (one mutex); the session enders are
// called without it held.
#pragma once

#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "common/status.h"

namespace mapserver {

// The registry's file in the data folder.
inline constexpr char kRobotsFileName[] = "robots.json";

// What a registered robot may do (the client library has its own RobotRole in this namespace).
enum class RegisteredRobotRole : uint8_t { kMapper = 1, kLocalizeOnly = 2, kViewer = 3 };

struct RobotRegistration {
  std::string robot_id;
  std::string map_id;
  RegisteredRobotRole role = RegisteredRobotRole::kMapper;
  double registered_timestamp_s = 0.0;
  uint64_t generation = 0;  // bumped by every register / rotate of this robot
};

// A registration with its new token: the only time the token exists outside the robot.
struct NewRobotToken {
  RobotRegistration registration;
  std::string token;
};

// A new 256-bit secret from OpenSSL's generator, "ms1_" + 64 lowercase hex digits.
std::string NewRobotSecret();
// SHA-256 of `salt` followed by `token`, as 64 lowercase hex digits.
std::string SaltedTokenHash(std::string_view salt, std::string_view token);

class RobotRegistry {
 public:
  // Reads `path` when it exists (a missing file: no robots yet), dropping the registrations of
  // maps for which `map_exists` is false, and migrating raw tokens to salted hashes (the file
  // is then rewritten). DATA_LOSS naming the file when it is corrupt; UNAVAILABLE when it cannot
  // be rewritten.
  static StatusOr<std::unique_ptr<RobotRegistry>> Open(std::string path,
                                                       const std::function<bool(std::string_view)>& map_exists);

  // Registers (or re-registers: a new role and token) the robot; stored before it returns.
  StatusOr<NewRobotToken> Register(std::string_view robot_id, std::string_view map_id, RegisteredRobotRole role,
                                   double now_s);
  // A new token for a registered robot (the old one stops working); NOT_FOUND naming robot_id.
  StatusOr<NewRobotToken> Rotate(std::string_view map_id, std::string_view robot_id);
  // Removes the registration; NOT_FOUND naming robot_id.
  Status Revoke(std::string_view map_id, std::string_view robot_id);
  // The registrations of `map_id` ("" for all), ordered by (map, robot).
  std::vector<RobotRegistration> List(std::string_view map_id) const;
  // NOT_FOUND naming robot_id when the robot is not registered on the map.
  StatusOr<RobotRegistration> Find(std::string_view map_id, std::string_view robot_id) const;
  std::optional<RobotRegistration> FindByToken(std::string_view token) const;
  // Drops the robots of a deleted map (a failed rewrite only logs: loading skips them too).
  void ForgetMap(std::string_view map_id);

  // Calls `end` when the robot is re-registered, rotated or revoked, until RemoveSessionEnder.
  uint64_t AddSessionEnder(std::string_view map_id, std::string_view robot_id, std::function<void()> end);
  void RemoveSessionEnder(uint64_t id);

 private:
  struct Entry {
    RobotRegistration registration;
    std::string salt_hex;
    std::string token_hash_hex;
  };
  using Key = std::pair<std::string, std::string>;  // (map id, robot id)

  explicit RobotRegistry(std::string path) : path_(std::move(path)) {}
  Status SaveLocked() const;  // mutex_ held
  NewRobotToken SetTokenLocked(Entry& entry);  // mutex_ held
  void EndSessions(const Key& key);

  const std::string path_;
  mutable std::mutex mutex_;
  std::map<Key, Entry> entries_;  // guarded by mutex_
  uint64_t next_generation_ = 1;  // guarded by mutex_
  std::map<uint64_t, std::pair<Key, std::function<void()>>> enders_;  // guarded by mutex_
  uint64_t next_ender_ = 1;                                            // guarded by mutex_
};

}  // namespace mapserver
