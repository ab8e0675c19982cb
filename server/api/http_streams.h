// The HTTP API's server-sent event streams as StreamBodies (server/http/http_types.h): they hold
// no thread while they wait; a map change or a new pose wakes them, and the HTTP front then asks
// for the next events on a worker.
//
//   ChangeEvents  GET /api/v1/maps/{id}/changes: one `block` event per block changed after
//                 `since_version` (catch-up), then the blocks of each integrated scan; ends with
//                 an `error` event when the map is deleted, and at shutdown.
//   PoseEvents    GET /api/v1/maps/{id}/poses: the latest pose of each robot of the map, then
//                 every new pose of them.
// StreamQuota bounds the open streams in all and per bearer token.
// Thread-safety: as StreamBody says; StreamQuota is safe from any thread.
#pragma once

#include <cstddef>
#include <cstdint>
#include <map>
#include <memory>
#include <mutex>
#include <string>

#include "common/status.h"
#include "server/http/http_types.h"
#include "server/service/change_feed.h"

namespace mapserver {
class MapHandle;
class MapRuntime;
class IngestHub;
}  // namespace mapserver

namespace mapserver::api {

// Event streams open at once: at most `max_total`, and `max_per_token` per bearer token (the
// key; "" without auth).
class StreamQuota : public std::enable_shared_from_this<StreamQuota> {
 public:
  StreamQuota(size_t max_total, size_t max_per_token) : max_total_(max_total), max_per_token_(max_per_token) {}
  // A ticket that holds one stream's place until it is destroyed. RESOURCE_EXHAUSTED naming
  // `authorization` (per token) or the server's limit.
  StatusOr<std::shared_ptr<void>> Acquire(const std::string& token);

 private:
  void Release(const std::string& token);
  const size_t max_total_, max_per_token_;
  std::mutex mutex_;
  size_t total_ = 0;                       // guarded by mutex_
  std::map<std::string, size_t> per_token_;  // guarded by mutex_
};

// `ticket` (from StreamQuota) is held for the stream's life.
// How /changes writes a block: its cells as JSON objects (the default), its cells as the packed
// records in base64 (`format=binary`), or only its key and version (`cells=false`).
enum class ChangeEventForm { kJsonCells, kPackedCells, kKeysOnly };

std::shared_ptr<http::StreamBody> MakeChangeEvents(service::ChangeFeed feed, ChangeEventForm form,
                                                   std::shared_ptr<void> ticket);
std::shared_ptr<http::StreamBody> MakePoseEvents(std::shared_ptr<MapHandle> map, const MapRuntime& runtime,
                                                 IngestHub& hub, std::shared_ptr<void> ticket);

}  // namespace mapserver::api
