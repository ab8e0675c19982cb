#include "server/storage_health.h"

namespace mapserver {

StorageHealth::StorageHealth(std::function<Status()> probe, std::chrono::milliseconds period)
    : probe_(std::move(probe)), period_(period) {
  ProbeOnce();
  thread_ = std::thread([this] {
    std::unique_lock lock(mutex_);
    while (!stop_) {
      if (wake_.wait_for(lock, period_, [this] { return stop_; })) break;
      lock.unlock();
      ProbeOnce();
      lock.lock();
    }
  });
}

StorageHealth::~StorageHealth() {
  {
    std::lock_guard lock(mutex_);
    stop_ = true;
  }
  wake_.notify_all();
  thread_.join();
}

void StorageHealth::ProbeOnce() {
  const Status s = probe_();
  std::lock_guard lock(mutex_);
  detail_ = s.ok() ? std::string() : "storage unreachable: " + s.ToString();
  ok_.store(s.ok());
}

std::string StorageHealth::detail() const {
  std::lock_guard lock(mutex_);
  return detail_;
}

}  // namespace mapserver
