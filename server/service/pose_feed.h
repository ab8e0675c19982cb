// The poses of a fleet as a feed: the one subscription behind gRPC
// LocalizationService.StreamPoses and HTTP /api/v1/maps/{map_id}/poses, which only encode what it
// hands them. Transport-free.
//
// A feed opens with the latest pose of each of its initial robots, then carries every pose the
// hub publishes that passes its filter. It listens from construction, before the latest poses
// are read, so no pose falls in between (one may come twice: as latest and live). Beyond
// `max_queued` poses not taken the oldest are dropped (a live view, not a log).
// Thread-safety: the hub's integrators push; one reader calls TakePoses / WaitForPose.
#pragma once

#include <chrono>
#include <cstddef>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "common/status.h"
#include "server/ingest_hub.h"
#include "server/map_runtime.h"

namespace mapserver::service {

inline constexpr size_t kMaxQueuedPoses = 1024;

class PoseFeed {
 public:
  using Filter = std::function<bool(const RobotPose&)>;

  // `hub` and `runtime` must outlive the feed. The initial robots' latest poses are read at the
  // first TakePoses (those that fail `filter` are left out).
  PoseFeed(IngestHub& hub, const MapRuntime& runtime, Filter filter, std::vector<std::string> initial_robots,
           size_t max_queued = kMaxQueuedPoses);
  ~PoseFeed();  // stops listening
  PoseFeed(const PoseFeed&) = delete;
  PoseFeed& operator=(const PoseFeed&) = delete;

  // Called after every queued pose (short, must not block: an event stream posts a wake-up);
  // replaces the previous one, null for none.
  void SetWake(std::function<void()> wake);

  // The initial robots' latest poses (first call only), then every pose queued since, oldest first;
  // empty when none came. Does not wait.
  std::vector<RobotPose> TakePoses();

  // Waits at most `timeout` for a queued pose (returns early at shutdown).
  void WaitForPose(std::chrono::milliseconds timeout);

  // CANCELLED once the server shuts down; OK while the feed goes on.
  Status Ended() const;

 private:
  struct Queue;
  IngestHub& hub_;
  const MapRuntime& runtime_;
  const Filter filter_;
  std::vector<std::string> initial_robots_;  // emptied by the first TakePoses
  bool opened_ = false;
  std::shared_ptr<Queue> queue_;  // shared with the listener, which may run just after removal
  uint64_t listener_ = 0;
};

}  // namespace mapserver::service
