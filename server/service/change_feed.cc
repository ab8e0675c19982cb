#include "server/service/change_feed.h"

namespace mapserver::service {

ChangeFeed::ChangeFeed(std::shared_ptr<MapHandle> map, const MapRuntime& runtime, uint64_t since_version)
    : map_(std::move(map)), runtime_(runtime), cursor_(since_version) {}

std::vector<BlockVersion> ChangeFeed::TakeChanges() {
  const uint64_t covered = map_->map().version();
  if (covered <= cursor_) return {};
  std::vector<BlockVersion> changes = map_->map().BlocksChangedSince(cursor_);
  cursor_ = covered;
  return changes;
}

void ChangeFeed::WaitForChange(std::chrono::milliseconds timeout) const {
  map_->WaitForVersionAbove(cursor_, timeout, runtime_.shutdown_flag());
}

Status ChangeFeed::Ended() const {
  if (runtime_.shutting_down()) return Status(StatusCode::kCancelled, "the server is shutting down");
  if (map_->deleted()) return NotFoundError("map_id: map " + map_->info().map_id + " was deleted");
  return Status::Ok();
}

}  // namespace mapserver::service
