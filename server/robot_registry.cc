#include "server/robot_registry.h"

#include <spdlog/spdlog.h>

#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>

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

StatusOr<std::unique_ptr<RobotRegistry>> RobotRegistry::Open(std::string path,
                                                              const std::function<bool(std::string_view)>& map_exists) {
  std::unique_ptr<RobotRegistry> registry(new RobotRegistry(std::move(path)));
  std::ifstream file(registry->path_, std::ios::binary);
  if (!file) return registry;  // no robot registered yet
  std::ostringstream text;
  text << file.rdbuf();
  size_t migrated = 0;
  try {
    const json j = json::parse(text.str());
    for (const json& item : j.at("robots")) {
      Entry entry;
      RobotRegistration& robot = entry.registration;
      robot.robot_id = item.at("robot_id").get<std::string>();
      robot.map_id = item.at("map_id").get<std::string>();
      const auto role = RoleFromName(item.at("role").get<std::string>());
      if (!role) return DataLossError(registry->path_ + ": unknown role of robot " + Quoted(robot.robot_id));
      robot.role = *role;
      robot.registered_timestamp_s = item.at("registered_timestamp_s").get<double>();
      if (item.contains("token")) {
        // Written before tokens were hashed: hash it now; the raw token leaves the file below.
        entry.salt_hex = RandomHex(kSaltBytes);
        entry.token_hash_hex = SaltedTokenHash(entry.salt_hex, item.at("token").get<std::string>());
        ++migrated;
      } else {
        entry.salt_hex = item.at("salt").get<std::string>();
        entry.token_hash_hex = item.at("token_sha256").get<std::string>();
        if (!IsLowerHex(entry.salt_hex, 2 * kSaltBytes) || !IsLowerHex(entry.token_hash_hex, 64)) {
          return DataLossError(registry->path_ + ": malformed salt or token hash of robot " + Quoted(robot.robot_id));
        }
      }
      if (!map_exists(robot.map_id)) continue;  // its map was deleted before the rewrite
      robot.generation = registry->next_generation_++;
      registry->entries_[{robot.map_id, robot.robot_id}] = std::move(entry);
    }
  } catch (const json::exception& e) {
    return DataLossError(registry->path_ + ": corrupt: " + e.what());
  }
  if (migrated > 0) {
    std::lock_guard lock(registry->mutex_);
    MAPSERVER_RETURN_IF_ERROR(registry->SaveLocked());
    spdlog::warn("{}: {} robot tokens were stored in clear; they are salted hashes now (the robots keep their tokens)",
                 registry->path_, migrated);
  }
  return registry;
}

Status RobotRegistry::SaveLocked() const {
  json list = json::array();
  for (const auto& [key, entry] : entries_) {
    const RobotRegistration& robot = entry.registration;
    list.push_back({{"robot_id", robot.robot_id},
                    {"map_id", robot.map_id},
                    {"role", std::string(RoleName(robot.role))},
                    {"salt", entry.salt_hex},
                    {"token_sha256", entry.token_hash_hex},
                    {"registered_timestamp_s", robot.registered_timestamp_s}});
  }
  const json document = {{"robots", list}};
  return WriteFileDurably(path_, document.dump(1));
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
    if (Status saved = SaveLocked(); !saved.ok()) {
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
    if (Status saved = SaveLocked(); !saved.ok()) {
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
    if (Status saved = SaveLocked(); !saved.ok()) {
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
    // Registrations of a deleted map are also ignored when loading, so a failed rewrite is safe.
    if (!removed.empty()) {
      if (Status saved = SaveLocked(); !saved.ok()) spdlog::warn("robots file not rewritten: {}", saved.ToString());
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
