// How many threads the ingest hub gives one frame's integration (CommitThreadsFor), and the
// priority of its threads.
#include "server/ingest_hub.h"

#include <gtest/gtest.h>
#include <sys/resource.h>

#include <algorithm>
#include <atomic>
#include <condition_variable>
#include <cstring>
#include <map>
#include <tuple>
#include <chrono>
#include <filesystem>
#include <fstream>
#include <memory>
#include <mutex>
#include <set>
#include <sstream>
#include <string>
#include <thread>
#include <utility>
#include <vector>

#include "server/core/dynamics/estimators.h"
#include "server/data_dir.h"
#include "proto/convert.h"
#include "storage/scan_log.h"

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
  options.estimate_workers = 2;
  IngestHub hub(**runtime, options);
  ASSERT_TRUE(hub.PrepareMap(*handle).ok());  // starts the map's 2 estimate and 1 integrate threads
  // The threads set their priority first thing; give them a moment to start.
  int raised = 0;
  for (int attempt = 0; attempt < 200 && raised < 3; ++attempt) {
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
    raised = 0;
    for (const int nice : NiceValuesOfThisProcessThreads()) raised += nice == std::min(19, base + 3) ? 1 : 0;
  }
  EXPECT_EQ(raised, 3) << "threads at nice " << base + 3;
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

  std::unique_ptr<IngestHub> NewHub(IngestHubOptions options = AllStatic()) {
    auto hub = std::make_unique<IngestHub>(*runtime_, std::move(options));
    listener_ = hub->AddPoseListener([this](const RobotPose& pose) {
      std::lock_guard lock(mutex_);
      published_.emplace_back(pose.robot_id, pose.seq);
    });
    return hub;
  }

  static IngestHubOptions AllStatic() {
    IngestHubOptions options;
    options.dynamics.estimator = dynamics::kAllStaticEstimator;
    return options;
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

// WallFrame(seq) as a robot sends it: the bytes another node logs.
std::string WallFrameBytes(uint64_t seq) {
  const auto frame = WallFrame(seq);
  v1::ScanFrame wire;
  wire.set_seq(seq);
  wire.set_timestamp_s(frame->timestamp_s);
  wire.set_point_count(static_cast<uint32_t>(frame->points_sensor.size()));
  std::string points(frame->points_sensor.size() * 16, '\0');
  for (size_t i = 0; i < frame->points_sensor.size(); ++i) {
    const auto& p = frame->points_sensor[i];
    const float v[4] = {p.x, p.y, p.z, p.intensity};
    std::memcpy(points.data() + i * 16, v, 16);
  }
  wire.set_points(points);
  *wire.mutable_t_odom_base() = proto::TransformToProto(frame->T_odom_base);
  *wire.mutable_t_base_sensor() = proto::TransformToProto(Transform3d::Identity());
  *wire.mutable_t_map_sensor() = proto::TransformToProto(*frame->T_map_sensor);
  return wire.SerializeAsString();
}

// A cluster writer's fill: it queues what other nodes logged after its last queued position,
// not the positions this node appended and queued itself (nor counts them), skips a record
// that is no frame instead of stalling the map behind it, and the map integrates every frame
// once, in log order.
TEST_F(IngestHubQueueTest, FillFromLogQueuesWhatOthersLoggedOnceAndSkipsABadRecord) {
  auto hub = NewHub();
  ASSERT_TRUE(hub->PrepareMap(map_).ok());
  for (uint64_t seq = 1; seq <= 5; ++seq) {
    auto appended = storage::AppendAndWait(runtime_->scan_log(), "m", {"a", seq}, WallFrameBytes(seq));
    ASSERT_TRUE(appended.ok()) << appended.status().ToString();
    ASSERT_EQ(appended->position, seq);
  }
  hub->Enqueue(map_, 2, "a", WallFrame(2));  // appended through this node: its `done` came
  hub->Enqueue(map_, 4, "a", WallFrame(4));
  auto filled = hub->FillFromLog(map_);
  ASSERT_TRUE(filled.ok()) << filled.status().ToString();
  EXPECT_EQ(*filled, 3u) << "positions 1, 3 and 5 came from the log";
  WaitForPoses(5);
  std::vector<std::pair<std::string, uint64_t>> expected = {{"a", 1}, {"a", 2}, {"a", 3}, {"a", 4}, {"a", 5}};
  EXPECT_EQ(Published(), expected);
  ASSERT_TRUE(storage::AppendAndWait(runtime_->scan_log(), "m", {"b", 1}, "not a frame").ok());
  ASSERT_TRUE(storage::AppendAndWait(runtime_->scan_log(), "m", {"b", 2}, WallFrameBytes(2)).ok());
  size_t queued = 0;
  for (int fill = 0; fill < 3; ++fill) {
    filled = hub->FillFromLog(map_);
    ASSERT_TRUE(filled.ok()) << filled.status().ToString();
    queued += *filled;
  }
  EXPECT_EQ(queued, 1u) << "position 6 is skipped, 7 queued once";
  WaitForPoses(6);
  expected.emplace_back("b", 2);
  EXPECT_EQ(Published(), expected);
  EXPECT_EQ(map_->map().scan_count(), 6u);
  EXPECT_EQ(hub->pending("m"), 0u);
  hub->RemovePoseListener(listener_);
}

// Every cell of a map in a 100 m box, sorted by cell.
std::vector<mapping::CellReading> AllCells(const mapping::MultiClassMap& map) {
  mapping::RegionFilter filter;
  filter.min_reflectance = -1.f;
  auto cells = map.ReadRegion(Eigen::AlignedBox3d(Eigen::Vector3d(-50, -50, -50), Eigen::Vector3d(50, 50, 50)), filter);
  std::sort(cells.begin(), cells.end(), [](const mapping::CellReading& a, const mapping::CellReading& b) {
    return std::tie(a.cell.x, a.cell.y, a.cell.z) < std::tie(b.cell.x, b.cell.y, b.cell.z);
  });
  return cells;
}

// Three robots' frames interleaved in the log, estimated by 3 workers at once with an estimator
// that remembers each robot's earlier scans (diffseq): the map equals, cell by cell and bit for
// bit, the map of one pipeline per robot integrating the same frames one after another in log
// order.
TEST_F(IngestHubQueueTest, ParallelEstimationGivesTheMapOfSequentialIntegrationInLogOrder) {
  IngestHubOptions options;
  options.dynamics.estimator = dynamics::kDiffSeqEstimator;
  options.estimate_workers = 3;
  auto hub = NewHub(options);
  ASSERT_TRUE(hub->PrepareMap(map_).ok());
  const std::vector<std::string> robots = {"a", "b", "c"};
  std::vector<std::pair<std::string, std::shared_ptr<const pipeline::IngestFrame>>> log;
  for (uint64_t seq = 1; seq <= 8; ++seq) {
    for (size_t r = 0; r < robots.size(); ++r) {
      // Each robot drives its own lane and moves by its own step, so the robots' walls overlap.
      auto frame = std::make_shared<pipeline::IngestFrame>(*WallFrame(seq));
      Transform3d pose = *frame->T_map_sensor;
      pose.translation().x() = 0.3 * static_cast<double>(seq * (r + 1));
      pose.translation().y() = 0.7 * static_cast<double>(r);
      frame->T_odom_base = pose;
      frame->T_map_sensor = pose;
      log.emplace_back(robots[r], frame);
    }
  }
  for (size_t i = 0; i < log.size(); ++i) hub->Enqueue(map_, i + 1, log[i].first, log[i].second);
  WaitForPoses(log.size());
  ASSERT_EQ(Published().size(), log.size());
  for (size_t i = 0; i < log.size(); ++i) {
    EXPECT_EQ(Published()[i], std::make_pair(log[i].first, log[i].second->seq)) << "log position " << i + 1;
  }

  NewMap reference;
  reference.map_id = "sequential";
  ASSERT_TRUE(runtime_->CreateMap(reference).ok());
  auto sequential = runtime_->FindMap("sequential");
  ASSERT_TRUE(sequential.ok());
  std::map<std::string, std::unique_ptr<pipeline::RobotPipeline>> pipelines;
  for (const auto& [robot, frame] : log) {
    auto& pipeline = pipelines[robot];
    if (!pipeline) {
      auto made = pipeline::RobotPipeline::Create(robot, options.dynamics);
      ASSERT_TRUE(made.ok()) << made.status().ToString();
      pipeline = std::move(*made);
    }
    ASSERT_TRUE(pipeline->Process(*frame, (*sequential)->map()).ok());
  }
  const auto parallel_cells = AllCells(map_->map());
  const auto sequential_cells = AllCells((*sequential)->map());
  ASSERT_EQ(parallel_cells.size(), sequential_cells.size());
  ASSERT_GT(parallel_cells.size(), 100u);
  size_t moving_or_movable = 0;
  for (size_t i = 0; i < parallel_cells.size(); ++i) {
    const mapping::CellEstimate& p = parallel_cells[i].estimate;
    const mapping::CellEstimate& s = sequential_cells[i].estimate;
    ASSERT_EQ(parallel_cells[i].cell, sequential_cells[i].cell);
    EXPECT_EQ(p.hits, s.hits);
    EXPECT_EQ(p.misses, s.misses);
    EXPECT_EQ(p.last_break_scan, s.last_break_scan);
    for (size_t k = 0; k < p.histogram.size(); ++k) EXPECT_EQ(p.histogram[k], s.histogram[k]) << "cell " << i;
    moving_or_movable += s.histogram[0] < 0.99f ? 1 : 0;
  }
  // The estimator did label something not static: its history mattered.
  EXPECT_GT(moving_or_movable, 0u);
}

// Two robots' frames are estimated at the same time: robot a's estimation waits (in the test
// hook) until robot b's has started, which a single estimate stage would never let happen (the
// wait would time out), and robot a's second frame is not estimated before its first is done.
TEST_F(IngestHubQueueTest, TwoRobotsAreEstimatedAtOnceAndEachInItsOwnOrder) {
  std::mutex mutex;
  std::condition_variable changed;
  std::vector<std::pair<std::string, uint64_t>> started;
  bool b_started = false;
  bool a_waited_for_b = false;
  IngestHubOptions options = AllStatic();
  options.estimate_workers = 2;
  options.before_estimate = [&](const std::string& robot, uint64_t seq) {
    std::unique_lock lock(mutex);
    started.emplace_back(robot, seq);
    if (robot == "b") b_started = true;
    changed.notify_all();
    if (robot == "a" && seq == 1) {
      a_waited_for_b = changed.wait_for(lock, std::chrono::seconds(30), [&] { return b_started; });
    }
  };
  auto hub = NewHub(options);
  ASSERT_TRUE(hub->PrepareMap(map_).ok());
  hub->Enqueue(map_, 1, "a", WallFrame(1));
  hub->Enqueue(map_, 2, "a", WallFrame(2));
  hub->Enqueue(map_, 3, "b", WallFrame(1));
  WaitForPoses(3);
  EXPECT_TRUE(a_waited_for_b);
  std::lock_guard lock(mutex);
  ASSERT_EQ(started.size(), 3u);
  // a/1 and b/1 at once, in either order (the second worker skips a/2: a is busy); a/2 only
  // after a/1 is done.
  const std::set<std::pair<std::string, uint64_t>> first_two(started.begin(), started.begin() + 2);
  const std::set<std::pair<std::string, uint64_t>> a1_b1 = {{"a", 1}, {"b", 1}};
  EXPECT_EQ(first_two, a1_b1);
  EXPECT_EQ(started[2], std::make_pair(std::string("a"), uint64_t{2}));
  const std::vector<std::pair<std::string, uint64_t>> log_order = {{"a", 1}, {"a", 2}, {"b", 1}};
  EXPECT_EQ(Published(), log_order);
}

// Who labelled which frames is kept per robot and travels in its checkpoint: a hub restored from
// the checkpoint a flush stores reports the same runs.
TEST_F(IngestHubQueueTest, TheSourcesOfARobotsFramesSurviveInItsCheckpoint) {
  auto hub = NewHub();
  ASSERT_TRUE(hub->PrepareMap(map_).ok());
  auto edge = std::make_shared<pipeline::IngestFrame>(*WallFrame(2));
  edge->probabilities.assign(edge->points_sensor.size(), DynamicProbabilities::Certain(DynamicType::kMovable));
  edge->probabilities_source = "edge";
  hub->Enqueue(map_, 1, "a", WallFrame(1));
  hub->Enqueue(map_, 2, "a", edge);
  hub->Enqueue(map_, 3, "a", WallFrame(3));
  hub->Enqueue(map_, 4, "a", WallFrame(4));
  WaitForPoses(4);
  const std::vector<pipeline::SourceRun> expected = {
      {"all-static", 1, 1, 1}, {"robot:edge", 2, 2, 1}, {"all-static", 3, 4, 2}};
  EXPECT_EQ(hub->ProbabilitiesSources("m", "a"), expected);
  EXPECT_TRUE(hub->ProbabilitiesSources("m", "nobody").empty());
  EXPECT_TRUE(hub->ProbabilitiesSources("other-map", "a").empty());  // robot ids are per map
  v1::RobotInfo info;
  SourceRunsToProto(hub->ProbabilitiesSources("m", "a"), &info);
  ASSERT_EQ(info.probabilities_sources_size(), 3);
  EXPECT_EQ(info.probabilities_sources(2).source(), "all-static");
  EXPECT_EQ(info.probabilities_sources(2).first_seq(), 3u);
  EXPECT_EQ(info.probabilities_sources(2).last_seq(), 4u);
  EXPECT_EQ(info.probabilities_sources(2).frames(), 2u);

  const auto stored = hub->CheckpointsAt("m", 4);
  ASSERT_EQ(stored.size(), 1u);
  EXPECT_EQ(stored[0].first, 4u);
  hub->RemovePoseListener(listener_);
  hub->Stop();
  auto restarted = NewHub();
  restarted->RestoreCheckpoints(map_, {stored[0].second});
  EXPECT_EQ(restarted->ProbabilitiesSources("m", "a"), expected);
  // The restored latest pose names its frame's source too.
  auto pose = restarted->GetPose("a", std::nullopt);
  ASSERT_TRUE(pose.ok()) << pose.status().ToString();
  EXPECT_EQ(pose->seq, 4u);
  EXPECT_EQ(pose->probabilities_source, "all-static");
}

}  // namespace
}  // namespace mapserver
