#include "server/robot_registry.h"

#include <spdlog/spdlog.h>

#include <algorithm>
#include <cerrno>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>
#include <system_error>

#include "server/secrets.h"

namespace mapserver {
namespace {

using json = nlohmann::json;

constexpr size_t kSaltBytes = 16;
constexpr char kTokenPrefix[] = "ms1_";

std::string_view RoleName(RegisteredRobotRole role) {
  switch (role) {
    case RegisteredRobotRole::kMapper:
      return "mapper";
    case RegisteredRobotRole::kLocalizeOnly:
      return "localize-only";
    case RegisteredRobotRole::kViewer:
      return "viewer";
  }
  return "mapper";
}

std::optional<RegisteredRobotRole> RoleFromName(std::string_view name) {
  for (RegisteredRobotRole role :
       {RegisteredRobotRole::kMapper, RegisteredRobotRole::kLocalizeOnly, RegisteredRobotRole::kViewer}) {
    if (RoleName(role) == name) return role;
  }
  return std::nullopt;
}

std::string Quoted(std::string_view text) {
  std::string out;
  out.reserve(text.size() + 2);
  out.push_back('"');
  out.append(text);
  out.push_back('"');
  return out;
}

Status NotRegistered(std::string_view map_id, std::string_view robot_id) {
  return NotFoundError("robot_id: robot " + Quoted(robot_id) + " is not registered for map " + Quoted(map_id));
}

bool IsLowerHex(std::string_view text, size_t digits) {
  if (text.size() != digits) return false;
  for (char c : text) {
    if (!((c >= '0' && c <= '9') || (c >= 'a' && c <= 'f'))) return false;
  }
  return true;
}

}  // namespace

std::string NewRobotSecret() {
  std::string token(kTokenPrefix);
  token.append(RandomHex(32));
  return token;
}

std::string SaltedTokenHash(std::string_view salt, std::string_view token) {
  std::string salted(salt);
  salted.append(token);
  return Sha256Hex(salted);
}

namespace {

// A stored robot: the registration without its ids (they are the record's key) as JSON, with
// the field names of robots.json.
storage::RobotRecord RecordOf(const RobotRegistration& robot, const std::string& salt_hex,
                              const std::string& token_hash_hex) {
  const json value = {{"role", std::string(RoleName(robot.role))},
                      {"registered_timestamp_s", robot.registered_timestamp_s},
                      {"generation", robot.generation},
                      {"salt", salt_hex},
                      {"token_sha256", token_hash_hex}};
  return {robot.map_id, robot.robot_id, value.dump()};
}

Status CorruptRecord(const storage::RobotRecord& record, std::string_view what) {
  return DataLossError("robot store: corrupt record of robot " + Quoted(record.robot_id) + " on map " +
                       Quoted(record.map_id) + ": " + std::string(what));
}

}  // namespace

StatusOr<RobotRegistry::Entry> RobotRegistry::EntryOf(const storage::RobotRecord& record) {
  Entry entry;
  RobotRegistration& robot = entry.registration;
  robot.robot_id = record.robot_id;
  robot.map_id = record.map_id;
  try {
    const json j = json::parse(record.value);
    const auto role = RoleFromName(j.at("role").get<std::string>());
    if (!role) return CorruptRecord(record, "unknown role");
    robot.role = *role;
    robot.registered_timestamp_s = j.at("registered_timestamp_s").get<double>();
    robot.generation = j.at("generation").get<uint64_t>();
    entry.salt_hex = j.at("salt").get<std::string>();
    entry.token_hash_hex = j.at("token_sha256").get<std::string>();
  } catch (const json::exception& e) {
    return CorruptRecord(record, e.what());
  }
  if (!IsLowerHex(entry.salt_hex, 2 * kSaltBytes) || !IsLowerHex(entry.token_hash_hex, 64)) {
    return CorruptRecord(record, "malformed salt or token hash");
  }
  return entry;
}

Status RobotRegistry::Refresh() {
  auto records = store_.List();
  if (!records.ok()) return records.status();
  std::map<Key, Entry> fresh;
  for (const storage::RobotRecord& record : *records) {
    StatusOr<Entry> parsed = EntryOf(record);
    if (!parsed.ok()) return parsed.status();
    fresh[{record.map_id, record.robot_id}] = std::move(*parsed);
  }
  std::vector<Key> changed;  // a new token or a revocation elsewhere ends the sessions here
  {
    std::lock_guard lock(mutex_);
    for (const auto& [key, entry] : entries_) {
      auto it = fresh.find(key);
      if (it == fresh.end() || it->second.token_hash_hex != entry.token_hash_hex) changed.push_back(key);
    }
    for (const auto& [key, entry] : fresh) {
      next_generation_ = std::max(next_generation_, entry.registration.generation + 1);
    }
    entries_ = std::move(fresh);
  }
  for (const Key& key : changed) EndSessions(key);
  return Status::Ok();
}

StatusOr<std::unique_ptr<RobotRegistry>> RobotRegistry::Open(storage::RobotStore& store, const std::string& legacy_file,
                                                              const std::function<bool(std::string_view)>& map_exists) {
  std::unique_ptr<RobotRegistry> registry(new RobotRegistry(store));
  auto records = store.List();
  if (!records.ok()) return records.status();
  uint64_t max_generation = 0;
  for (const storage::RobotRecord& record : *records) {
    StatusOr<Entry> parsed = EntryOf(record);
    if (!parsed.ok()) return parsed.status();
    Entry& entry = *parsed;
    const RobotRegistration& robot = entry.registration;
    if (!map_exists(robot.map_id)) {
      // Its map was deleted and ForgetMap's delete did not get through: done now.
      if (Status deleted = store.Delete(robot.map_id, robot.robot_id); !deleted.ok()) {
        spdlog::warn("robot {} of the deleted map {} not removed from the store: {}", robot.robot_id, robot.map_id,
                     deleted.ToString());
      }
      continue;
    }
    max_generation = std::max(max_generation, robot.generation);
    registry->entries_[{robot.map_id, robot.robot_id}] = std::move(entry);
  }
  registry->next_generation_ = max_generation + 1;
  std::error_code error;
  if (!legacy_file.empty() && std::filesystem::exists(legacy_file, error)) {
    if (records->empty()) {
      MAPSERVER_RETURN_IF_ERROR(registry->ImportLegacyFile(legacy_file, map_exists));
    } else {
      // Imported before (a crash between the import and the rename), or put back by hand.
      spdlog::warn("{}: not imported: the database holds robot registrations already; remove or rename the file",
                   legacy_file);
    }
  }
  return registry;
}

Status RobotRegistry::ReadLegacyFile(const std::string& path, std::vector<Entry>& entries, size_t& raw_tokens) {
  std::ifstream file(path, std::ios::binary);
  if (!file) return UnavailableError(path + ": cannot read: " + std::strerror(errno));
  std::ostringstream text;
  text << file.rdbuf();
  raw_tokens = 0;
  try {
    const json j = json::parse(text.str());
    for (const json& item : j.at("robots")) {
      Entry entry;
      RobotRegistration& robot = entry.registration;
      robot.robot_id = item.at("robot_id").get<std::string>();
      robot.map_id = item.at("map_id").get<std::string>();
      const auto role = RoleFromName(item.at("role").get<std::string>());
      if (!role) return DataLossError(path + ": unknown role of robot " + Quoted(robot.robot_id));
      robot.role = *role;
      robot.registered_timestamp_s = item.at("registered_timestamp_s").get<double>();
      if (item.contains("token")) {
        // Written before tokens were hashed: hash it now; the raw token leaves the file.
        entry.salt_hex = RandomHex(kSaltBytes);
        entry.token_hash_hex = SaltedTokenHash(entry.salt_hex, item.at("token").get<std::string>());
        ++raw_tokens;
      } else {
        entry.salt_hex = item.at("salt").get<std::string>();
        entry.token_hash_hex = item.at("token_sha256").get<std::string>();
        if (!IsLowerHex(entry.salt_hex, 2 * kSaltBytes) || !IsLowerHex(entry.token_hash_hex, 64)) {
          return DataLossError(path + ": malformed salt or token hash of robot " + Quoted(robot.robot_id));
        }
      }
      entries.push_back(std::move(entry));
    }
  } catch (const json::exception& e) {
    return DataLossError(path + ": corrupt: " + e.what());
  }
  return Status::Ok();
}

Status RobotRegistry::WriteLegacyFile(const std::string& path, const std::vector<Entry>& entries) {
  json list = json::array();
  for (const Entry& entry : entries) {
    const RobotRegistration& robot = entry.registration;
    list.push_back({{"robot_id", robot.robot_id},
                    {"map_id", robot.map_id},
                    {"role", std::string(RoleName(robot.role))},
                    {"salt", entry.salt_hex},
                    {"token_sha256", entry.token_hash_hex},
                    {"registered_timestamp_s", robot.registered_timestamp_s}});
  }
  const json document = {{"robots", list}};
  return WriteFileDurably(path, document.dump(1));
}

Status RobotRegistry::ImportLegacyFile(const std::string& path,
                                       const std::function<bool(std::string_view)>& map_exists) {
  std::vector<Entry> entries;
  size_t raw_tokens = 0;
  MAPSERVER_RETURN_IF_ERROR(ReadLegacyFile(path, entries, raw_tokens));
  if (raw_tokens > 0) {
    // The raw tokens leave the file first: neither the store nor the renamed file ever holds one.
    MAPSERVER_RETURN_IF_ERROR(WriteLegacyFile(path, entries));
    spdlog::warn("{}: {} robot tokens were stored in clear; they are salted hashes now (the robots keep their tokens)",
                 path, raw_tokens);
  }
  std::map<Key, Entry> imported;
  for (Entry& entry : entries) {
    if (!map_exists(entry.registration.map_id)) continue;  // its map was deleted before the rewrite
    entry.registration.generation = next_generation_++;
    const Key key{entry.registration.map_id, entry.registration.robot_id};
    imported[key] = std::move(entry);  // the last entry of a robot wins
  }
  std::vector<storage::RobotRecord> records;
  records.reserve(imported.size());
  for (const auto& [key, entry] : imported) {
    records.push_back(RecordOf(entry.registration, entry.salt_hex, entry.token_hash_hex));
  }
  // One write: a crash before it leaves the file to import again, one after it the store.
  MAPSERVER_RETURN_IF_ERROR(store_.PutAll(records));
  const std::string migrated = path + ".migrated";
  MAPSERVER_RETURN_IF_ERROR(RenameDurably(path, migrated));
  std::lock_guard lock(mutex_);
  entries_ = std::move(imported);
  spdlog::info("{}: imported {} robot registrations into the database; the file is now {} and no longer read", path,
               records.size(), migrated);
  return Status::Ok();
}

NewRobotToken RobotRegistry::SetTokenLocked(Entry& entry) {
  NewRobotToken out;
  out.token = NewRobotSecret();
  entry.salt_hex = RandomHex(kSaltBytes);
  entry.token_hash_hex = SaltedTokenHash(entry.salt_hex, out.token);
  entry.registration.generation = next_generation_++;
  out.registration = entry.registration;
  return out;
}

StatusOr<NewRobotToken> RobotRegistry::Register(std::string_view robot_id, std::string_view map_id,
                                                RegisteredRobotRole role, double now_s) {
  NewRobotToken out;
  const Key key{std::string(map_id), std::string(robot_id)};
  {
    std::lock_guard lock(mutex_);
    std::optional<Entry> previous;
    if (auto it = entries_.find(key); it != entries_.end()) previous = it->second;
    Entry& entry = entries_[key];
    entry.registration = {key.second, key.first, role, now_s, 0};
    out = SetTokenLocked(entry);
    if (Status saved = store_.Put(RecordOf(entry.registration, entry.salt_hex, entry.token_hash_hex)); !saved.ok()) {
      if (previous) {
        entries_[key] = *previous;
      } else {
        entries_.erase(key);
      }
      return saved;
    }
  }
  EndSessions(key);  // a re-registration replaces the token of the running sessions too
  return out;
}

StatusOr<NewRobotToken> RobotRegistry::Rotate(std::string_view map_id, std::string_view robot_id) {
  NewRobotToken out;
  const Key key{std::string(map_id), std::string(robot_id)};
  {
    std::lock_guard lock(mutex_);
    auto it = entries_.find(key);
    if (it == entries_.end()) return NotRegistered(map_id, robot_id);
    const Entry previous = it->second;
    out = SetTokenLocked(it->second);
    if (Status saved = store_.Put(RecordOf(it->second.registration, it->second.salt_hex, it->second.token_hash_hex));
        !saved.ok()) {
      it->second = previous;
      return saved;
    }
  }
  EndSessions(key);
  return out;
}

Status RobotRegistry::Revoke(std::string_view map_id, std::string_view robot_id) {
  const Key key{std::string(map_id), std::string(robot_id)};
  {
    std::lock_guard lock(mutex_);
    auto it = entries_.find(key);
    if (it == entries_.end()) return NotRegistered(map_id, robot_id);
    const Entry previous = it->second;
    entries_.erase(it);
    if (Status saved = store_.Delete(map_id, robot_id); !saved.ok()) {
      entries_[key] = previous;
      return saved;
    }
  }
  EndSessions(key);
  return Status::Ok();
}

std::vector<RobotRegistration> RobotRegistry::List(std::string_view map_id) const {
  std::lock_guard lock(mutex_);
  std::vector<RobotRegistration> out;
  for (const auto& [key, entry] : entries_) {
    if (map_id.empty() || key.first == map_id) out.push_back(entry.registration);
  }
  return out;
}

StatusOr<RobotRegistration> RobotRegistry::Find(std::string_view map_id, std::string_view robot_id) const {
  std::lock_guard lock(mutex_);
  const auto it = entries_.find({std::string(map_id), std::string(robot_id)});
  if (it == entries_.end()) return NotRegistered(map_id, robot_id);
  return it->second.registration;
}

std::optional<RobotRegistration> RobotRegistry::FindByToken(std::string_view token) const {
  if (token.empty()) return std::nullopt;
  std::lock_guard lock(mutex_);
  std::optional<RobotRegistration> found;
  // Every registration is compared (constant time per hash), so the time taken does not tell
  // which robot, if any, the token belongs to.
  for (const auto& [key, entry] : entries_) {
    if (ConstantTimeEquals(SaltedTokenHash(entry.salt_hex, token), entry.token_hash_hex)) found = entry.registration;
  }
  return found;
}

void RobotRegistry::ForgetMap(std::string_view map_id) {
  std::vector<Key> removed;
  {
    std::lock_guard lock(mutex_);
    for (auto it = entries_.begin(); it != entries_.end();) {
      if (it->first.first == map_id) {
        removed.push_back(it->first);
        it = entries_.erase(it);
      } else {
        ++it;
      }
    }
    // Registrations of a deleted map are dropped at Open too, so a failed delete is safe.
    for (const Key& key : removed) {
      if (Status deleted = store_.Delete(key.first, key.second); !deleted.ok()) {
        spdlog::warn("robot {} of map {} not removed from the store: {}", key.second, key.first, deleted.ToString());
      }
    }
  }
  for (const Key& key : removed) EndSessions(key);
}

uint64_t RobotRegistry::AddSessionEnder(std::string_view map_id, std::string_view robot_id, std::function<void()> end) {
  std::lock_guard lock(mutex_);
  const uint64_t id = next_ender_++;
  enders_.emplace(id, std::make_pair(Key{std::string(map_id), std::string(robot_id)}, std::move(end)));
  return id;
}

void RobotRegistry::RemoveSessionEnder(uint64_t id) {
  std::lock_guard lock(mutex_);
  enders_.erase(id);
}

void RobotRegistry::EndSessions(const Key& key) {
  std::vector<std::function<void()>> ends;
  {
    std::lock_guard lock(mutex_);
    for (const auto& [id, ender] : enders_) {
      if (ender.first == key) ends.push_back(ender.second);
    }
  }
  for (const auto& end : ends) end();
}

}  // namespace mapserver
