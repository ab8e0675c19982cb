// The robots registered on the maps, as the server's registry stores them
// (server/robot_registry.h): one record per (map, robot) whose value is opaque here (the
// registry's encoding of role, registration time, generation, token salt and hash; never a
// token).
// Thread-safety: every method may be called concurrently; writes are serialised.
#pragma once

#include <span>
#include <string>
#include <string_view>
#include <vector>

#include "common/status.h"

namespace mapserver::storage {

struct RobotRecord {
  std::string map_id;    // 1..255 bytes
  std::string robot_id;  // 1..255 bytes
  std::string value;     // opaque
  bool operator==(const RobotRecord&) const = default;
};

class RobotStore {
 public:
  virtual ~RobotStore() = default;

  // Stores every record (each replacing the one of its map and robot) in one durable write:
  // all or none. INVALID_ARGUMENT for a bad id (nothing stored).
  virtual Status PutAll(std::span<const RobotRecord> records) = 0;
  Status Put(const RobotRecord& record) { return PutAll(std::span<const RobotRecord>(&record, 1)); }
  // Removes the record of the robot on the map, durably; OK when there is none.
  virtual Status Delete(std::string_view map_id, std::string_view robot_id) = 0;
  // Every record, ordered by map id and then robot id, each by its key (length first, then
  // bytes).
  virtual StatusOr<std::vector<RobotRecord>> List() = 0;
};

}  // namespace mapserver::storage
