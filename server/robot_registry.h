// The robots registered on the server's maps and their bearer tokens, stored through a
// storage::RobotStore (the data folder's database: storage/rocksdb_storage.h; synced writes).
//
// Tokens at rest: each record holds a random 16-byte salt and SHA-256(salt || token), never the
// token. A token is shown once, when it is made (Register, Rotate); a backup or a copy of the
// data folder gives away none. New tokens are 256 random bits from OpenSSL's generator
// ("ms1_" + 64 hex digits). FindByToken hashes the presented token with each robot's salt and
// compares in constant time.
//
// The file of earlier versions, `<data_dir>/robots.json` (the same fields as JSON), is imported
// at Open when the store holds no robot yet, and then renamed to robots.json.migrated, so that a
// restart does not import it again. A file of the oldest format (raw "token" fields) is first
// migrated in place: hashed, rewritten, the raw tokens gone; the robots keep their tokens.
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
#include "storage/robot_store.h"

namespace mapserver {

// The registry's file of earlier versions in the data folder, and its name once imported.
inline constexpr char kRobotsFileName[] = "robots.json";
inline constexpr char kMigratedRobotsFileName[] = "robots.json.migrated";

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
  // Loads the robots of `store`, dropping (and deleting) the registrations of maps for which
  // `map_exists` is false. When `legacy_file` is not "" and exists (robots.json) and the store
  // holds no robot, imports the file's robots into the store in one write and renames it to
  // `legacy_file` + ".migrated" (a store that holds robots leaves the file as it is, with a
  // warning). DATA_LOSS naming the file when it is corrupt, or for a corrupt stored record;
  // the store's errors; UNAVAILABLE when the file cannot be rewritten or renamed.
  static StatusOr<std::unique_ptr<RobotRegistry>> Open(storage::RobotStore& store, const std::string& legacy_file,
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
  // Reads the store again (robots registered, rotated or revoked by other nodes sharing it); the
  // sessions of robots whose token changed or that were revoked end.
  Status Refresh();
  // Drops the robots of a deleted map (a failed delete only logs: Open drops them too).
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

  explicit RobotRegistry(storage::RobotStore& store) : store_(store) {}
  // A stored record decoded; DATA_LOSS naming it when corrupt.
  static StatusOr<Entry> EntryOf(const storage::RobotRecord& record);
  // Reads robots.json into `entries` (raw tokens hashed; `raw_tokens` counts them).
  static Status ReadLegacyFile(const std::string& path, std::vector<Entry>& entries, size_t& raw_tokens);
  static Status WriteLegacyFile(const std::string& path, const std::vector<Entry>& entries);
  Status ImportLegacyFile(const std::string& path, const std::function<bool(std::string_view)>& map_exists);
  NewRobotToken SetTokenLocked(Entry& entry);  // mutex_ held
  void EndSessions(const Key& key);

  storage::RobotStore& store_;
  mutable std::mutex mutex_;
  std::map<Key, Entry> entries_;  // guarded by mutex_
  uint64_t next_generation_ = 1;  // guarded by mutex_
  std::map<uint64_t, std::pair<Key, std::function<void()>>> enders_;  // guarded by mutex_
  uint64_t next_ender_ = 1;                                            // guarded by mutex_
};

}  // namespace mapserver
