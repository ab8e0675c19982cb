// Whether the node's storage answers, probed in the background (for /readyz and gRPC health):
// a JetStream engine that cannot reach its servers' quorum must not look ready. The probe runs
// on its own thread every `period`, so that a readiness request never waits on the network.
// Thread-safety: ok() and detail() may be called from any thread.
#pragma once

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <functional>
#include <mutex>
#include <string>
#include <thread>

#include "common/status.h"

namespace mapserver {

class StorageHealth {
 public:
  // Probes once before returning (so that ok() is meaningful at once), then every `period`.
  StorageHealth(std::function<Status()> probe, std::chrono::milliseconds period);
  ~StorageHealth();
  StorageHealth(const StorageHealth&) = delete;
  StorageHealth& operator=(const StorageHealth&) = delete;

  bool ok() const { return ok_.load(); }
  // "" while ok, else what the last probe said.
  std::string detail() const;

 private:
  void ProbeOnce();

  const std::function<Status()> probe_;
  const std::chrono::milliseconds period_;
  std::atomic<bool> ok_{false};
  mutable std::mutex mutex_;
  std::condition_variable wake_;
  std::string detail_;  // guarded by mutex_
  bool stop_ = false;   // guarded by mutex_
  std::thread thread_;
};

}  // namespace mapserver
