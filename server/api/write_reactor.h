// Server-streaming reactors shared by the services: one whose messages come from a worker
// thread of its own, and one that finishes at once with a status. Both are raw (ByteBuffer)
// reactors, as every method of ours is registered raw (raw_calls.h).
// Thread-safety: see WorkerWriteReactor.
#pragma once

#include <grpcpp/support/server_callback.h>

#include <condition_variable>
#include <functional>
#include <mutex>
#include <thread>
#include <utility>

#include "server/api/grpc_status.h"
#include "server/api/raw_calls.h"
#include "server/api/unimplemented.h"
#include "common/status.h"

namespace mapserver::api {

// A server-streaming reactor whose messages are produced by `body` on a thread of its own:
// Write blocks until the message is sent (false once the call is cancelled or broken), and the
// call finishes with the body's status. Keeps long waits (live changes) and slow work (exports)
// off gRPC's callback threads. Messages are encoded on the worker.
template <typename Response>
class WorkerWriteReactor final : public grpc::ServerWriteReactor<grpc::ByteBuffer> {
 public:
  using Body = std::function<Status(WorkerWriteReactor&)>;

  explicit WorkerWriteReactor(Body body) {
    // The worker waits for `worker_` to be assigned: OnDone reads it.
    std::lock_guard lock(mutex_);
    worker_ = std::thread([this, run = std::move(body)] {
      { std::lock_guard started(mutex_); }
      const Status status = run(*this);
      // Nothing of `this` is touched after Finish: OnDone may delete it at once.
      this->Finish(cancelled() ? grpc::Status::CANCELLED : ToGrpcStatus(status));
    });
  }

  bool Write(const Response& message) {
    grpc::ByteBuffer bytes;
    if (!SerializeMessage(message, &bytes).ok()) return false;
    std::unique_lock lock(mutex_);
    if (cancelled_ || broken_) return false;
    pending_ = std::move(bytes);
    writing_ = true;
    lock.unlock();
    this->StartWrite(&pending_);
    lock.lock();
    write_done_.wait(lock, [this] { return !writing_; });
    return !cancelled_ && !broken_;
  }

  bool cancelled() const {
    std::lock_guard lock(mutex_);
    return cancelled_;
  }

  void OnWriteDone(bool ok) override {
    {
      std::lock_guard lock(mutex_);
      writing_ = false;
      if (!ok) broken_ = true;
    }
    write_done_.notify_all();
  }

  void OnCancel() override {
    std::lock_guard lock(mutex_);
    cancelled_ = true;
  }

  void OnDone() override {
    if (worker_.get_id() == std::this_thread::get_id()) {
      worker_.detach();
    } else if (worker_.joinable()) {
      worker_.join();
    }
    delete this;
  }

 private:
  mutable std::mutex mutex_;
  std::condition_variable write_done_;
  grpc::ByteBuffer pending_;
  bool writing_ = false;    // guarded by mutex_
  bool cancelled_ = false;  // guarded by mutex_
  bool broken_ = false;     // guarded by mutex_
  std::thread worker_;
};

inline grpc::ServerWriteReactor<grpc::ByteBuffer>* FinishedWriter(const Status& status) {
  return new internal::FinishedWriteReactor<grpc::ByteBuffer>(ToGrpcStatus(status));
}

}  // namespace mapserver::api
