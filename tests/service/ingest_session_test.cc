// The ingest session without a transport: what it refuses at Open, how it answers frames, and how
// a rotated token ends it. Frames are SYNTHETIC (a few points on a line); the store is the real
// RocksDB of a temporary data folder.
#include "server/service/ingest_session.h"

#include <gtest/gtest.h>

#include <chrono>
#include <condition_variable>
#include <cstring>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include "common/packed_probabilities.h"
#include "proto/convert.h"
#include "server/core/dynamics/estimators.h"
#include "server/data_dir.h"
#include "server/service/pose_feed.h"
#include "storage/fault_injection.h"
#include "storage/memory_storage.h"
#include "tests/testdata/testdata.h"

namespace mapserver::service {
namespace {

// A SYNTHETIC frame of `n` points 5 m ahead of the sensor, at the map pose x = seq [m] (provided).
v1::ScanFrame LineFrame(uint64_t seq, size_t n = 50) {
  v1::ScanFrame f;
  f.set_seq(seq);
  f.set_timestamp_s(0.1 * static_cast<double>(seq));
  f.set_point_count(static_cast<uint32_t>(n));
  std::string bytes(n * 16, '\0');
  for (size_t i = 0; i < n; ++i) {
    const float v[4] = {5.f, -1.f + 0.04f * static_cast<float>(i), 0.f, 0.5f};
    std::memcpy(bytes.data() + i * 16, v, 16);
  }
  f.set_points(bytes);
  Transform3d pose = Transform3d::Identity();
  pose.translation().x() = static_cast<double>(seq);
  *f.mutable_t_odom_base() = proto::TransformToProto(pose);
  *f.mutable_t_base_sensor() = proto::TransformToProto(Transform3d::Identity());
  *f.mutable_t_map_sensor() = proto::TransformToProto(pose);
  return f;
}

// What a session said to its sink, waited on by the test.
struct Heard {
  std::mutex mutex;
  std::condition_variable changed;
  std::map<uint64_t, FrameAck> acks;  // by seq
  size_t poses = 0;
  bool cancelled = false;

  SessionSink Sink() {
    return {
        .ack =
            [this](const FrameAck& ack) {
              std::lock_guard lock(mutex);
              acks[ack.seq] = ack;
              changed.notify_all();
            },
        .pose =
            [this](const RobotPose&) {
              std::lock_guard lock(mutex);
              ++poses;
              changed.notify_all();
            },
        .cancel =
            [this] {
              std::lock_guard lock(mutex);
              cancelled = true;
              changed.notify_all();
            },
    };
  }
  template <typename Predicate>
  bool WaitFor(Predicate done, std::chrono::seconds timeout = std::chrono::seconds(20)) {
    std::unique_lock lock(mutex);
    return changed.wait_for(lock, timeout, done);
  }
};

class IngestSessionTest : public ::testing::Test {
 protected:
  void SetUp() override {
    MapRuntime::Options options;
    options.data_dir = dir_.path();
    options.flush_interval_s = 0.0;
    auto runtime = OpenDataDirRuntime(options);
    ASSERT_TRUE(runtime.ok()) << runtime.status().ToString();
    runtime_ = std::move(*runtime);
    NewMap map;
    map.map_id = "m";
    ASSERT_TRUE(runtime_->CreateMap(map).ok());
    ASSERT_TRUE(runtime_->RegisterRobot("r1", "m", RegisteredRobotRole::kMapper).ok());
    IngestHubOptions hub_options;
    hub_options.dynamics.estimator = dynamics::kAllStaticEstimator;
    hub_ = std::make_unique<IngestHub>(*runtime_, hub_options);
  }
  void TearDown() override {
    if (hub_) hub_->Stop();
    if (runtime_) {
      EXPECT_TRUE(runtime_->Close().ok());
    }
  }

  StatusOr<std::unique_ptr<IngestSession>> Open(const std::string& robot_id) {
    IngestLimits limits;
    limits.max_points_per_frame = 1000;
    limits.max_frames_per_s = 1000.0;
    return IngestSession::Open(*runtime_, *hub_, limits, "m", robot_id);
  }

  testdata::TempDir dir_;
  std::unique_ptr<MapRuntime> runtime_;
  std::unique_ptr<IngestHub> hub_;
};

TEST_F(IngestSessionTest, OpenRefusesUnknownRobotsAndMapsNamingTheField) {
  auto unregistered = Open("r2");
  ASSERT_FALSE(unregistered.ok());
  EXPECT_EQ(unregistered.status().code(), StatusCode::kNotFound);
  EXPECT_NE(unregistered.status().message().find("session_start.robot_id"), std::string::npos)
      << unregistered.status().message();

  auto malformed = Open("../r1");
  ASSERT_FALSE(malformed.ok());
  EXPECT_EQ(malformed.status().code(), StatusCode::kInvalidArgument);
  EXPECT_NE(malformed.status().message().find("session_start.robot_id"), std::string::npos);

  auto no_map = IngestSession::Open(*runtime_, *hub_, IngestLimits{}, "nowhere", "r1");
  ASSERT_FALSE(no_map.ok());
  EXPECT_EQ(no_map.status().code(), StatusCode::kNotFound);
}

TEST_F(IngestSessionTest, FramesAreAckedDurableOnceAndRejectionsNameTheField) {
  auto session = Open("r1");
  ASSERT_TRUE(session.ok()) << session.status().ToString();
  EXPECT_EQ((*session)->terms().last_durable_seq, 0u);
  EXPECT_EQ((*session)->terms().limits.max_points_per_frame, 1000u);
  EXPECT_FALSE((*session)->terms().map_origin.has_value());
  Heard heard;
  (*session)->Start(heard.Sink());
  EXPECT_TRUE(runtime_->ListRobots("m")->front().connected);

  v1::ScanFrame too_many = LineFrame(1, 1001);  // above max_points_per_frame
  (*session)->Submit(too_many);
  for (uint64_t seq = 2; seq <= 4; ++seq) (*session)->Submit(LineFrame(seq));
  (*session)->Submit(LineFrame(3));  // resent
  ASSERT_TRUE(heard.WaitFor([&] { return heard.acks.size() == 4 && heard.poses >= 3; }));
  EXPECT_TRUE((*session)->Close().ok());
  EXPECT_FALSE(runtime_->ListRobots("m")->front().connected);

  EXPECT_FALSE(heard.acks[1].durable);
  EXPECT_NE(heard.acks[1].rejection.find("point_count"), std::string::npos) << heard.acks[1].rejection;
  for (uint64_t seq = 2; seq <= 4; ++seq) {
    EXPECT_TRUE(heard.acks[seq].durable) << seq;
    EXPECT_EQ(heard.acks[seq].rejection, "") << seq;
  }
  // The resent frame 3 was answered after the first: as a duplicate (the map's own entry for 3
  // is the later answer).
  EXPECT_TRUE(heard.acks[3].duplicate);
  EXPECT_FALSE(heard.acks[4].duplicate);

  // The next session resumes after the last durable frame.
  auto next = Open("r1");
  ASSERT_TRUE(next.ok());
  EXPECT_EQ((*next)->terms().last_durable_seq, 4u);
  auto log_last = runtime_->scan_log().LastFor("m", "r1");
  ASSERT_TRUE(log_last.ok());
  EXPECT_EQ(log_last->value_or(0), 4u);
}

TEST_F(IngestSessionTest, ARotatedTokenEndsTheSessionAndCancelsAnIdleOne) {
  auto session = Open("r1");
  ASSERT_TRUE(session.ok());
  Heard heard;
  (*session)->Start(heard.Sink());
  EXPECT_FALSE((*session)->Over());
  ASSERT_TRUE(runtime_->RotateRobotToken("m", "r1").ok());
  EXPECT_TRUE((*session)->TokenEnded());
  EXPECT_TRUE((*session)->Over());
  // WaitForTurn returns at once for an ended session.
  (*session)->WaitForTurn([] { return false; });
  // Idle after the rotation: the transport is told to cancel after kIdleSessionEndDelay.
  ASSERT_TRUE(heard.WaitFor([&] { return heard.cancelled; }, std::chrono::seconds(10)));
  const Status ended = (*session)->Close();
  EXPECT_EQ(ended.code(), StatusCode::kUnauthenticated);
  EXPECT_NE(ended.message().find("rotated or revoked"), std::string::npos);
  EXPECT_EQ((*session)->Close().code(), StatusCode::kUnauthenticated);  // idempotent
}

// A frame estimated on the robot: acked, mapped, and its pose says the robot's estimator.
TEST_F(IngestSessionTest, AFrameEstimatedOnTheRobotReportsItsSource) {
  auto session = Open("r1");
  ASSERT_TRUE(session.ok());
  std::mutex mutex;
  std::vector<RobotPose> poses;
  Heard heard;
  SessionSink sink = heard.Sink();
  const auto count_pose = sink.pose;
  sink.pose = [&, count_pose](const RobotPose& pose) {
    {
      std::lock_guard lock(mutex);
      poses.push_back(pose);
    }
    count_pose(pose);
  };
  (*session)->Start(std::move(sink));
  v1::ScanFrame edge = LineFrame(1);
  edge.set_probabilities(PackProbabilities(
      DynamicProbabilitiesPerPoint(edge.point_count(), DynamicProbabilities::Certain(DynamicType::kMovable))));
  edge.set_probabilities_source("robot-cnn");
  (*session)->Submit(edge);
  (*session)->Submit(LineFrame(2));  // estimated by the server
  ASSERT_TRUE(heard.WaitFor([&] { return heard.poses >= 2; }));
  EXPECT_TRUE((*session)->Close().ok());
  EXPECT_TRUE(heard.acks[1].durable);
  std::lock_guard lock(mutex);
  ASSERT_EQ(poses.size(), 2u);
  EXPECT_EQ(poses[0].probabilities_source, "robot:robot-cnn");
  EXPECT_EQ(poses[1].probabilities_source, "all-static");
  EXPECT_EQ(PoseToProto(poses[0]).probabilities_source(), "robot:robot-cnn");
}

// The pose feed behind both pose streams: the latest pose first, then live ones, filtered.
TEST_F(IngestSessionTest, APoseFeedOpensWithTheLatestPoseThenCarriesLiveOnes) {
  auto session = Open("r1");
  ASSERT_TRUE(session.ok());
  Heard heard;
  (*session)->Start(heard.Sink());
  (*session)->Submit(LineFrame(1));
  ASSERT_TRUE(heard.WaitFor([&] { return heard.poses >= 1; }));

  PoseFeed feed(*hub_, *runtime_, [](const RobotPose& pose) { return pose.map_id == "m"; }, {"r1"});
  PoseFeed elsewhere(*hub_, *runtime_, [](const RobotPose& pose) { return pose.map_id == "other"; }, {"r1"});
  std::vector<RobotPose> first = feed.TakePoses();
  ASSERT_EQ(first.size(), 1u);
  EXPECT_EQ(first[0].seq, 1u);
  EXPECT_EQ(first[0].robot_id, "r1");
  EXPECT_TRUE(feed.TakePoses().empty());  // nothing new
  EXPECT_TRUE(elsewhere.TakePoses().empty());  // its filter refuses r1's latest pose

  (*session)->Submit(LineFrame(2));
  std::vector<RobotPose> live;
  for (int i = 0; i < 100 && live.empty(); ++i) {
    feed.WaitForPose(std::chrono::milliseconds(100));
    live = feed.TakePoses();
  }
  ASSERT_EQ(live.size(), 1u);
  EXPECT_EQ(live[0].seq, 2u);
  EXPECT_NEAR(live[0].pose.T_map_base.translation().x(), 2.0, 1e-9);
  EXPECT_TRUE(elsewhere.TakePoses().empty());
  EXPECT_TRUE((*session)->Close().ok());

  EXPECT_TRUE(feed.Ended().ok());
  runtime_->BeginShutdown();
  EXPECT_EQ(feed.Ended().code(), StatusCode::kCancelled);
}

// The in-memory stores with faults injected into the scan log and the map store
// (storage/fault_injection.h), map "m", robot "r1" and a hub.
class IngestSessionFaultTest : public ::testing::Test {
 protected:
  void SetUp() override {
    MapRuntime::Options options;
    options.flush_interval_s = 0.0;
    auto runtime = MapRuntime::Open(options, {.scan_log = faulty_log, .map_store = faulty_store, .robot_store = robots});
    ASSERT_TRUE(runtime.ok()) << runtime.status().ToString();
    runtime_ = std::move(*runtime);
    NewMap map;
    map.map_id = "m";
    ASSERT_TRUE(runtime_->CreateMap(map).ok());
    ASSERT_TRUE(runtime_->RegisterRobot("r1", "m", RegisteredRobotRole::kMapper).ok());
    IngestHubOptions hub_options;
    hub_options.dynamics.estimator = dynamics::kAllStaticEstimator;
    hub_ = std::make_unique<IngestHub>(*runtime_, hub_options);
  }
  void TearDown() override {
    if (hub_) hub_->Stop();
    if (runtime_) {
      EXPECT_TRUE(runtime_->Close().ok());
    }
  }

  storage::InMemoryScanLog log;
  storage::InMemoryMapStore store;
  storage::InMemoryRobotStore robots;
  storage::FaultSwitches faults;
  storage::FaultInjectionScanLog faulty_log{log, faults};
  storage::FaultInjectionMapStore faulty_store{store, faults};
  std::unique_ptr<MapRuntime> runtime_;
  std::unique_ptr<IngestHub> hub_;
};

// A failed sync during an append: the robot hears no durable ack, sends the frame again, and it
// is stored once (storage/fault_injection.h over the in-memory stores).
TEST_F(IngestSessionFaultTest, AFailedSyncIsNotAckedAndTheResentFrameIsStoredOnce) {
  {
    auto session = IngestSession::Open(*runtime_, *hub_, IngestLimits{}, "m", "r1");
    ASSERT_TRUE(session.ok()) << session.status().ToString();
    Heard heard;
    (*session)->Start(heard.Sink());
    faults.FailNextSyncs(1);
    (*session)->Submit(LineFrame(1));
    ASSERT_TRUE(heard.WaitFor([&] { return heard.acks.count(1) == 1; }));
    EXPECT_FALSE(heard.acks[1].durable);
    EXPECT_NE(heard.acks[1].rejection.find("not stored"), std::string::npos) << heard.acks[1].rejection;
    EXPECT_NE(heard.acks[1].rejection.find("injected sync failure"), std::string::npos);
    EXPECT_EQ(faults.failed_syncs(), 1u);
    EXPECT_TRUE((*session)->Close().ok());
  }
  // The robot's next session resumes before the frame, which it sends again.
  auto session = IngestSession::Open(*runtime_, *hub_, IngestLimits{}, "m", "r1");
  ASSERT_TRUE(session.ok());
  EXPECT_EQ((*session)->terms().last_durable_seq, 0u);
  Heard heard;
  (*session)->Start(heard.Sink());
  (*session)->Submit(LineFrame(1));
  ASSERT_TRUE(heard.WaitFor([&] { return heard.acks.count(1) == 1 && heard.poses >= 1; }));
  EXPECT_TRUE(heard.acks[1].durable);
  EXPECT_FALSE(heard.acks[1].duplicate);
  EXPECT_TRUE((*session)->Close().ok());
  size_t records = 0;
  ASSERT_TRUE(log.Replay("m", 0, [&](const storage::LogRecord& record) {
                   EXPECT_EQ(record.frame.seq, 1u);
                   ++records;
                   return true;
                 }).ok());
  EXPECT_EQ(records, 1u);
}

// A frame not stored (a failed sync) holds the session's later frames back: they are refused,
// not appended (stored, they would leave a hole in the robot's seqs that the log keeps as
// skipped, and the first frame could never be stored); sent again from it, all are stored in
// order.
TEST_F(IngestSessionFaultTest, FramesAfterOneNotStoredAreRefusedUntilItIsSentAgain) {
  auto session = IngestSession::Open(*runtime_, *hub_, IngestLimits{}, "m", "r1");
  ASSERT_TRUE(session.ok()) << session.status().ToString();
  Heard heard;
  (*session)->Start(heard.Sink());
  faults.FailNextSyncs(1);
  (*session)->Submit(LineFrame(1));
  ASSERT_TRUE(heard.WaitFor([&] { return heard.acks.count(1) == 1; }));
  EXPECT_FALSE(heard.acks[1].durable);
  for (uint64_t seq = 2; seq <= 3; ++seq) (*session)->Submit(LineFrame(seq));
  ASSERT_TRUE(heard.WaitFor([&] { return heard.acks.count(3) == 1; }));
  for (uint64_t seq = 2; seq <= 3; ++seq) {
    EXPECT_FALSE(heard.acks[seq].durable) << seq;
    EXPECT_NE(heard.acks[seq].rejection.find("frame seq 1 of this session was not stored"), std::string::npos)
        << heard.acks[seq].rejection;
  }
  EXPECT_EQ(faults.failed_syncs(), 1u) << "frames 2 and 3 were not appended";
  for (uint64_t seq = 1; seq <= 3; ++seq) (*session)->Submit(LineFrame(seq));  // the robot sends again
  ASSERT_TRUE(heard.WaitFor([&] {
    return heard.acks[1].durable && heard.acks[2].durable && heard.acks[3].durable && heard.poses >= 3;
  }));
  EXPECT_TRUE((*session)->Close().ok());
  std::vector<uint64_t> seqs;
  ASSERT_TRUE(log.Replay("m", 0, [&](const storage::LogRecord& record) {
                   seqs.push_back(record.frame.seq);
                   return true;
                 }).ok());
  EXPECT_EQ(seqs, (std::vector<uint64_t>{1, 2, 3}));
}

TEST(FrameRateLimiterTest, ASecondsWorthIsSavedAndTheRestWaits) {
  FrameRateLimiter limiter(5.0);
  int waited = 0;
  for (int i = 0; i < 5; ++i) waited += limiter.WaitForToken([] { return false; }) ? 1 : 0;
  EXPECT_EQ(waited, 0);  // the burst of one second's worth
  EXPECT_TRUE(limiter.WaitForToken([] { return false; }));  // the sixth waits for a token
  // Giving up returns without a token.
  FrameRateLimiter slow(0.01);
  EXPECT_FALSE(slow.WaitForToken([] { return false; }));  // the one saved token
  EXPECT_FALSE(slow.WaitForToken([] { return true; }));   // none left: gives up at once
}

}  // namespace
}  // namespace mapserver::service
