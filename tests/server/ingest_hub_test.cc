// How many threads the ingest hub gives one frame's integration (CommitThreadsFor), and the
// priority of its threads.
#include "server/ingest_hub.h"

#include <gtest/gtest.h>
#include <sys/resource.h>

#include <atomic>
#include <chrono>
#include <filesystem>
#include <fstream>
#include <memory>
#include <mutex>
#include <sstream>
#include <string>
#include <thread>
#include <utility>
#include <vector>

#include "server/core/dynamics/estimators.h"
#include "server/data_dir.h"

#include "tests/testdata/testdata.h"

namespace mapserver {
namespace {

TEST(CommitThreadsTest, IntegrationUsesOnlyTheCoresOtherStagesLeaveFree) {
  // 2 cores, one map: its next frame is being estimated -> one thread; nothing else -> both.
  EXPECT_EQ(CommitThreadsFor(2, 2, 1), 1);
  EXPECT_EQ(CommitThreadsFor(2, 2, 0), 2);
  // Never more than configured, never fewer than one, whatever the count says.
  EXPECT_EQ(CommitThreadsFor(4, 16, 3), 4);
  EXPECT_EQ(CommitThreadsFor(8, 16, 10), 6);
  EXPECT_EQ(CommitThreadsFor(8, 4, 6), 1);
  EXPECT_EQ(CommitThreadsFor(1, 16, 0), 1);
  EXPECT_EQ(CommitThreadsFor(3, 2, -1), 2);
}

// The nice value of each thread of this process (/proc/self/task/*/stat, field 19).
std::vector<int> NiceValuesOfThisProcessThreads() {
  std::vector<int> out;
  for (const auto& task : std::filesystem::directory_iterator("/proc/self/task")) {
    std::ifstream file(task.path() / "stat");
    std::string text;
    std::getline(file, text);  // one line
    // The command name (field 2) is in parentheses and may hold spaces: count from after it.
    const size_t close = text.rfind(')');
    if (close == std::string::npos) continue;
    std::istringstream fields(text.substr(close + 2));
    std::string field;
    for (int i = 3; i <= 19 && fields >> field; ++i) {
      if (i == 19) out.push_back(std::stoi(field));
    }
  }
  return out;
}

TEST(IngestHubTest, PipelineThreadsRunAtTheAddedNiceValue) {
  testdata::TempDir dir;
  MapRuntime::Options runtime_options;
  runtime_options.data_dir = dir.path();
  runtime_options.flush_interval_s = 0.0;
  auto runtime = OpenDataDirRuntime(runtime_options);
  ASSERT_TRUE(runtime.ok()) << runtime.status().ToString();
  NewMap map;
  map.map_id = "m";
  ASSERT_TRUE((*runtime)->CreateMap(map).ok());
  auto handle = (*runtime)->FindMap("m");
  ASSERT_TRUE(handle.ok());
  const int base = getpriority(PRIO_PROCESS, 0);
  IngestHubOptions options;
  options.thread_nice = 3;
  IngestHub hub(**runtime, options);
  ASSERT_TRUE(hub.PrepareMap(*handle).ok());  // starts the map's estimate and integrate threads
  // Both threads set their priority first thing; give them a moment to start.
  int raised = 0;
  for (int attempt = 0; attempt < 200 && raised < 2; ++attempt) {
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
    raised = 0;
    for (const int nice : NiceValuesOfThisProcessThreads()) raised += nice == std::min(19, base + 3) ? 1 : 0;
  }
  EXPECT_EQ(raised, 2) << "threads at nice " << base + 3;
  // The calling thread keeps its priority.
  EXPECT_EQ(getpriority(PRIO_PROCESS, 0), base);
}


// --- The hub's integrators: order, backpressure, shutdown ---

// A SYNTHETIC frame: a 4 m x 2 m wall of 400 points 5 m ahead of the sensor, at the map pose
// x = seq * 0.5 m (provided, so no localization runs).
std::shared_ptr<const pipeline::IngestFrame> WallFrame(uint64_t seq) {
  auto frame = std::make_shared<pipeline::IngestFrame>();
  frame->seq = seq;
  frame->timestamp_s = 0.1 * static_cast<double>(seq);
  for (int i = 0; i < 20; ++i) {
    for (int j = 0; j < 20; ++j) {
      frame->points_sensor.push_back({5.0f, -2.0f + 0.2f * static_cast<float>(i), -1.0f + 0.1f * static_cast<float>(j), 0.5f});
    }
  }
  Transform3d pose = Transform3d::Identity();
  pose.translation().x() = 0.5 * static_cast<double>(seq);
  frame->T_odom_base = pose;
  frame->T_map_sensor = pose;
  return frame;
}

class IngestHubQueueTest : public ::testing::Test {
 protected:
  void SetUp() override {
    MapRuntime::Options runtime_options;
    runtime_options.data_dir = dir_.path();
    runtime_options.flush_interval_s = 0.0;
    auto runtime = OpenDataDirRuntime(runtime_options);
    ASSERT_TRUE(runtime.ok()) << runtime.status().ToString();
    runtime_ = std::move(*runtime);
    NewMap map;
    map.map_id = "m";
    ASSERT_TRUE(runtime_->CreateMap(map).ok());
    auto handle = runtime_->FindMap("m");
    ASSERT_TRUE(handle.ok());
    map_ = *handle;
  }

  std::unique_ptr<IngestHub> NewHub() {
    IngestHubOptions options;
    options.dynamics.estimator = dynamics::kAllStaticEstimator;
    auto hub = std::make_unique<IngestHub>(*runtime_, options);
    listener_ = hub->AddPoseListener([this](const RobotPose& pose) {
      std::lock_guard lock(mutex_);
      published_.emplace_back(pose.robot_id, pose.seq);
    });
    return hub;
  }

  std::vector<std::pair<std::string, uint64_t>> Published() {
    std::lock_guard lock(mutex_);
    return published_;
  }

  // Waits (at most 60 s) until `count` poses were published.
  void WaitForPoses(size_t count) {
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(60);
    while (Published().size() < count && std::chrono::steady_clock::now() < deadline) {
      std::this_thread::sleep_for(std::chrono::milliseconds(5));
    }
  }

  testdata::TempDir dir_;
  std::unique_ptr<MapRuntime> runtime_;
  std::shared_ptr<MapHandle> map_;
  uint64_t listener_ = 0;
  std::mutex mutex_;
  std::vector<std::pair<std::string, uint64_t>> published_;
};

// Frames of two robots queued out of log order are integrated in log order, whatever the order
// they became durable in: position 1 (a, seq 1), 2 (b, seq 1), 3 (a, seq 2), 4 (b, seq 2).
TEST_F(IngestHubQueueTest, FramesOfSeveralRobotsAreIntegratedInLogOrder) {
  auto hub = NewHub();
  ASSERT_TRUE(hub->PrepareMap(map_).ok());
  hub->Enqueue(map_, 3, "a", WallFrame(2));
  hub->Enqueue(map_, 4, "b", WallFrame(2));
  hub->Enqueue(map_, 2, "b", WallFrame(1));
  // Nothing before position 1 arrives: nothing is integrated.
  std::this_thread::sleep_for(std::chrono::milliseconds(200));
  EXPECT_TRUE(Published().empty());
  EXPECT_EQ(map_->map().scan_count(), 0u);
  hub->Enqueue(map_, 1, "a", WallFrame(1));
  WaitForPoses(4);
  const std::vector<std::pair<std::string, uint64_t>> expected = {{"a", 1}, {"b", 1}, {"a", 2}, {"b", 2}};
  EXPECT_EQ(Published(), expected);
  EXPECT_EQ(map_->map().scan_count(), 4u);
  EXPECT_EQ(hub->pending("m"), 0u);
}

// A map holds at most max_pending_frames (16) frames not yet integrated: WaitForRoom blocks a
// session while 16 wait (here behind a missing position 1) and lets it go once they drain.
TEST_F(IngestHubQueueTest, SixteenQueuedFramesHoldTheNextSessionBackUntilTheyDrain) {
  auto hub = NewHub();
  ASSERT_TRUE(hub->PrepareMap(map_).ok());
  for (uint64_t position = 2; position <= 17; ++position) hub->Enqueue(map_, position, "a", WallFrame(position));
  EXPECT_EQ(hub->pending("m"), 16u);
  // Full: WaitForRoom returns only because the session gives up (asked every 100 ms).
  int asked = 0;
  hub->WaitForRoom("m", [&] { return ++asked >= 3; });
  EXPECT_GE(asked, 3);
  // Position 1 arrives: the queue drains and the session may go on without giving up.
  hub->Enqueue(map_, 1, "a", WallFrame(1));
  std::atomic<bool> gave_up{false};
  hub->WaitForRoom("m", [&] {
    gave_up = asked++ > 600;  // 60 s
    return gave_up.load();
  });
  EXPECT_FALSE(gave_up.load());
  EXPECT_LT(hub->pending("m"), 16u);
  WaitForPoses(17);
  EXPECT_EQ(Published().size(), 17u);
  for (size_t i = 0; i < Published().size(); ++i) EXPECT_EQ(Published()[i].second, i + 1);
}

// Stop with frames queued: it returns, the frames not yet integrated stay out of the map (the
// scan log replays them at the next start), a session waiting for room is let go, and frames
// queued after Stop are not integrated.
TEST_F(IngestHubQueueTest, StopWithFramesInFlightReturnsAndIntegratesNothingMore) {
  auto hub = NewHub();
  ASSERT_TRUE(hub->PrepareMap(map_).ok());
  for (uint64_t position = 2; position <= 17; ++position) hub->Enqueue(map_, position, "a", WallFrame(position));
  std::atomic<bool> waited{false};
  std::thread session([&] {
    hub->WaitForRoom("m", [] { return false; });  // never gives up: only Stop ends the wait
    waited = true;
  });
  std::this_thread::sleep_for(std::chrono::milliseconds(100));
  EXPECT_FALSE(waited.load());
  hub->Enqueue(map_, 1, "a", WallFrame(1));
  hub->Stop();  // frames are being integrated right now
  session.join();
  EXPECT_TRUE(waited.load());
  const size_t integrated = Published().size();
  EXPECT_LE(integrated, 17u);
  EXPECT_EQ(map_->map().scan_count(), integrated);
  hub->Enqueue(map_, 18, "a", WallFrame(18));
  std::this_thread::sleep_for(std::chrono::milliseconds(200));
  EXPECT_EQ(Published().size(), integrated);
  EXPECT_EQ(map_->map().scan_count(), integrated);
  hub->RemovePoseListener(listener_);
}

}  // namespace
}  // namespace mapserver
