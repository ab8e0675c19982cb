// The changed blocks of one map as a feed: the one cursor behind gRPC MapService.StreamChanges
// and HTTP /api/v1/maps/{map_id}/changes, which only encode what it hands them. Transport-free.
#pragma once

#include <atomic>
#include <chrono>
#include <cstdint>
#include <memory>
#include <utility>
#include <vector>

#include "server/core/mapping/keys.h"
#include "common/status.h"
#include "server/map_runtime.h"

namespace mapserver::service {

// What a change carries: every cell of the block (packed records, or JSON on HTTP) or only the
// block's key and version (for clients that fetch what they show another way, e.g. the viewer's
// tiles).
enum class ChangeContent { kCells, kKeysOnly };

// One block changed, at its latest version.
using BlockVersion = std::pair<mapping::BlockCoord, uint64_t>;

// Thread-safety: one reader (a stream) at a time.
class ChangeFeed {
 public:
  // The feed starts after `since_version` (0: every block of the map first).
  ChangeFeed(std::shared_ptr<MapHandle> map, const MapRuntime& runtime, uint64_t since_version);

  // The blocks changed since the previous call (or `since_version`), each once at its latest
  // version, in increasing version; empty when nothing changed. Every commit whose version the
  // feed has passed is complete in what it returned (the map stores its version after the
  // blocks, and the feed reads the version first).
  std::vector<BlockVersion> TakeChanges();

  // Waits at most `timeout` for a version the feed has not passed (returns early at shutdown).
  void WaitForChange(std::chrono::milliseconds timeout) const;

  // Why the feed is over: CANCELLED at shutdown, NOT_FOUND naming the map when it was deleted;
  // OK while it goes on.
  Status Ended() const;

  const std::shared_ptr<MapHandle>& map() const { return map_; }

 private:
  const std::shared_ptr<MapHandle> map_;
  const MapRuntime& runtime_;
  uint64_t cursor_;
};

}  // namespace mapserver::service
