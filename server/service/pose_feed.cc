#include "server/service/pose_feed.h"

#include <condition_variable>
#include <deque>
#include <mutex>
#include <optional>
#include <utility>

namespace mapserver::service {

struct PoseFeed::Queue {
  std::mutex mutex;
  std::condition_variable changed;
  std::deque<RobotPose> poses;  // guarded by mutex
  std::function<void()> wake;   // guarded by mutex
};

PoseFeed::PoseFeed(IngestHub& hub, const MapRuntime& runtime, Filter filter, std::vector<std::string> initial_robots,
                   size_t max_queued)
    : hub_(hub),
      runtime_(runtime),
      filter_(std::move(filter)),
      initial_robots_(std::move(initial_robots)),
      queue_(std::make_shared<Queue>()) {
  listener_ = hub_.AddPoseListener([queue = queue_, filter = filter_, max_queued](const RobotPose& pose) {
    if (filter && !filter(pose)) return;
    std::function<void()> wake;
    {
      std::lock_guard lock(queue->mutex);
      if (queue->poses.size() >= max_queued) queue->poses.pop_front();
      queue->poses.push_back(pose);
      wake = queue->wake;
    }
    queue->changed.notify_all();
    if (wake) wake();
  });
}

PoseFeed::~PoseFeed() { hub_.RemovePoseListener(listener_); }

void PoseFeed::SetWake(std::function<void()> wake) {
  std::lock_guard lock(queue_->mutex);
  queue_->wake = std::move(wake);
}

std::vector<RobotPose> PoseFeed::TakePoses() {
  std::vector<RobotPose> out;
  if (!opened_) {
    opened_ = true;
    for (const std::string& robot_id : initial_robots_) {
      StatusOr<RobotPose> latest = hub_.GetPose(robot_id, std::nullopt);
      if (latest.ok() && (!filter_ || filter_(*latest))) out.push_back(std::move(*latest));
    }
    initial_robots_.clear();
  }
  std::deque<RobotPose> queued;
  {
    std::lock_guard lock(queue_->mutex);
    queued.swap(queue_->poses);
  }
  for (RobotPose& pose : queued) out.push_back(std::move(pose));
  return out;
}

void PoseFeed::WaitForPose(std::chrono::milliseconds timeout) {
  std::unique_lock lock(queue_->mutex);
  queue_->changed.wait_for(lock, timeout, [&] { return !queue_->poses.empty() || runtime_.shutting_down(); });
}

Status PoseFeed::Ended() const {
  if (runtime_.shutting_down()) return Status(StatusCode::kCancelled, "the server is shutting down");
  return Status::Ok();
}

}  // namespace mapserver::service
