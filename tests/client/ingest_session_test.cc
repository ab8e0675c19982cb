// IngestSession against the fake server over loopback: flow control, resume without
// duplicates, rejections, skipping durable frames, argument and connection errors.

#include "client/ingest_session.h"

#include <gtest/gtest.h>

#include <chrono>
#include <cstring>
#include <memory>
#include <set>
#include <string>

#include "tests/client/fake_map_server.h"

namespace mapserver {
namespace {

using clienttest::FakeMapServer;
using clienttest::FakeServerOptions;

IngestFrame SyntheticFrame(uint64_t seq, size_t points = 100) {
  IngestFrame frame;
  frame.seq = seq;
  for (size_t i = 0; i < points; ++i) {
    const float v = static_cast<float>(seq) + static_cast<float>(i) * 0.25f;
    frame.scan.points_sensor.push_back({v, -v, 0.5f * v, 0.125f});
  }
  frame.scan.timestamp_s = 100.0 + 0.1 * static_cast<double>(seq);
  frame.T_odom_base.translation() = Eigen::Vector3d(static_cast<double>(seq), 2.0, 3.0);
  return frame;
}

std::unique_ptr<FakeMapServer> StartFake(const FakeServerOptions& options = {}) {
  auto fake = FakeMapServer::Start(options);
  EXPECT_TRUE(fake.ok()) << fake.status().ToString();
  return fake.ok() ? std::move(*fake) : nullptr;
}

MapClient ConnectTo(const FakeMapServer& fake, const std::string& token = "") {
  ClientOptions options;
  options.token = token;
  options.timeout_s = 5.0;
  auto client = MapClient::Connect(fake.target(), options);
  EXPECT_TRUE(client.ok()) << client.status().ToString();
  return std::move(*client);
}

IngestOptions SessionOptions(uint32_t window) {
  IngestOptions options;
  options.robot_id = "r1";
  options.map_id = "m1";
  options.max_in_flight = window;
  options.reconnect_delay_s = 0.01;
  return options;
}

std::vector<uint64_t> StoredSeqs(const FakeMapServer& fake) {
  std::vector<uint64_t> seqs;
  for (const v1::ScanFrame& frame : fake.stored_frames()) seqs.push_back(frame.seq());
  return seqs;
}

std::vector<uint64_t> Range(uint64_t first, uint64_t last) {
  std::vector<uint64_t> seqs;
  for (uint64_t s = first; s <= last; ++s) seqs.push_back(s);
  return seqs;
}

TEST(IngestSessionTest, FramesArriveWithTheirPointsAndPoses) {
  auto fake = StartFake();
  ASSERT_NE(fake, nullptr);
  MapClient client = ConnectTo(*fake);
  auto session = IngestSession::Open(client, SessionOptions(4));
  ASSERT_TRUE(session.ok()) << session.status().ToString();
  IngestFrame frame = SyntheticFrame(1, 7);
  frame.T_map_sensor = Transform3d::Identity();
  frame.T_map_sensor->translation() = Eigen::Vector3d(-1.5, 2.25, 9.0);
  frame.scan.ring = {0, 1, 2, 3, 4, 5, 300};
  frame.scan.sensor_id = "front";
  const std::vector<PointXYZI> points = frame.scan.points_sensor;
  ASSERT_TRUE((*session)->Send(std::move(frame)).ok());
  ASSERT_TRUE((*session)->Finish(10.0).ok());

  const auto stored = fake->stored_frames();
  ASSERT_EQ(stored.size(), 1u);
  EXPECT_EQ(stored[0].seq(), 1u);
  EXPECT_EQ(stored[0].point_count(), 7u);
  ASSERT_EQ(stored[0].points().size(), 7u * 16u);
  EXPECT_EQ(std::memcmp(stored[0].points().data(), points.data(), 7 * 16), 0);
  ASSERT_EQ(stored[0].rings().size(), 14u);
  EXPECT_EQ(static_cast<unsigned char>(stored[0].rings()[12]), 300 & 0xff);
  EXPECT_EQ(static_cast<unsigned char>(stored[0].rings()[13]), 300 >> 8);
  EXPECT_EQ(stored[0].sensor_id(), "front");
  EXPECT_DOUBLE_EQ(stored[0].t_odom_base().translation_m().x(), 1.0);
  EXPECT_DOUBLE_EQ(stored[0].t_map_sensor().translation_m().y(), 2.25);
  EXPECT_DOUBLE_EQ(stored[0].t_map_sensor().rotation().w(), 1.0);
  EXPECT_TRUE(stored[0].has_t_base_sensor());
  const IngestProgress progress = (*session)->progress();
  EXPECT_EQ(progress.frames_acked, 1u);
  EXPECT_EQ(progress.points_acked, 7u);
  EXPECT_EQ(progress.last_durable_seq, 1u);
  ASSERT_TRUE((*session)->latest_pose().has_value());
  EXPECT_EQ((*session)->latest_pose()->seq, 1u);
}

TEST(IngestSessionTest, SlowServerNeverHasMoreThanTheWindowInFlight) {
  FakeServerOptions options;
  options.ack_delay_ms = 15;
  auto fake = StartFake(options);
  ASSERT_NE(fake, nullptr);
  MapClient client = ConnectTo(*fake);
  constexpr uint32_t kWindow = 3;
  constexpr uint64_t kFrames = 20;
  auto session = IngestSession::Open(client, SessionOptions(kWindow));
  ASSERT_TRUE(session.ok()) << session.status().ToString();
  const auto start = std::chrono::steady_clock::now();
  for (uint64_t seq = 1; seq <= kFrames; ++seq) {
    ASSERT_TRUE((*session)->Send(SyntheticFrame(seq)).ok());
  }
  ASSERT_TRUE((*session)->Finish(30.0).ok());
  const double elapsed_s =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();

  EXPECT_EQ(StoredSeqs(*fake), Range(1, kFrames));
  EXPECT_LE(fake->max_in_flight(), kWindow);
  // The window is used, not just respected (a stop-and-wait client would give 1).
  EXPECT_EQ(fake->max_in_flight(), kWindow);
  EXPECT_LE((*session)->progress().max_in_flight_seen, kWindow);
  // Every ack takes 15 ms: a client that waits for acks cannot be faster than this.
  EXPECT_GE(elapsed_s, 0.015 * static_cast<double>(kFrames - kWindow));
}

TEST(IngestSessionTest, ResumesAfterADropWithoutResendingDurableFrames) {
  FakeServerOptions options;
  options.drop_after_stored = 7;
  // Frames 5, 6, 7 are durable but their acks are lost with the stream.
  options.withhold_acks_before_drop = 3;
  auto fake = StartFake(options);
  ASSERT_NE(fake, nullptr);
  MapClient client = ConnectTo(*fake);
  auto session = IngestSession::Open(client, SessionOptions(4));
  ASSERT_TRUE(session.ok()) << session.status().ToString();
  for (uint64_t seq = 1; seq <= 20; ++seq) {
    const Status sent = (*session)->Send(SyntheticFrame(seq));
    ASSERT_TRUE(sent.ok()) << sent.ToString();
  }
  const Status finished = (*session)->Finish(30.0);
  ASSERT_TRUE(finished.ok()) << finished.ToString();

  EXPECT_EQ(StoredSeqs(*fake), Range(1, 20));
  EXPECT_EQ(fake->duplicates_received(), 0u);
  for (const auto& [seq, count] : fake->received_counts()) {
    EXPECT_EQ(count, 1) << "seq " << seq << " arrived " << count << " times";
  }
  EXPECT_EQ(fake->received_counts().size(), 20u);
  const auto starts = fake->session_starts();
  ASSERT_EQ(starts.size(), 2u);
  EXPECT_FALSE(starts[0].resume);
  EXPECT_TRUE(starts[1].resume);
  const IngestProgress progress = (*session)->progress();
  EXPECT_EQ(progress.reconnects, 1u);
  EXPECT_EQ(progress.frames_acked, 20u);
  EXPECT_EQ(progress.last_durable_seq, 20u);
}

TEST(IngestSessionTest, GivesUpWhenReconnectingIsDisabled) {
  FakeServerOptions options;
  options.drop_after_stored = 2;
  auto fake = StartFake(options);
  ASSERT_NE(fake, nullptr);
  MapClient client = ConnectTo(*fake);
  IngestOptions session_options = SessionOptions(1);
  session_options.max_reconnects = 0;
  auto session = IngestSession::Open(client, session_options);
  ASSERT_TRUE(session.ok()) << session.status().ToString();
  Status status;
  for (uint64_t seq = 1; seq <= 5 && status.ok(); ++seq) status = (*session)->Send(SyntheticFrame(seq));
  if (status.ok()) status = (*session)->Finish(10.0);
  EXPECT_EQ(status.code(), StatusCode::kUnavailable) << status.ToString();
  EXPECT_NE(status.message().find("fake: stream dropped"), std::string::npos) << status.ToString();
}

TEST(IngestSessionTest, RejectionIsReportedWithSeqAndReason) {
  FakeServerOptions options;
  options.reject_seq = 3;
  auto fake = StartFake(options);
  ASSERT_NE(fake, nullptr);
  MapClient client = ConnectTo(*fake);
  auto session = IngestSession::Open(client, SessionOptions(1));
  ASSERT_TRUE(session.ok()) << session.status().ToString();
  Status status;
  for (uint64_t seq = 1; seq <= 6 && status.ok(); ++seq) status = (*session)->Send(SyntheticFrame(seq));
  if (status.ok()) status = (*session)->Finish(10.0);
  EXPECT_EQ(status.code(), StatusCode::kFailedPrecondition) << status.ToString();
  EXPECT_NE(status.message().find("frame seq 3 rejected"), std::string::npos) << status.ToString();
  EXPECT_NE(status.message().find("fake rejection"), std::string::npos) << status.ToString();
  const auto rejections = (*session)->rejections();
  ASSERT_EQ(rejections.size(), 1u);
  EXPECT_EQ(rejections[0].seq, 3u);
  EXPECT_EQ((*session)->progress().frames_rejected, 1u);
}

TEST(IngestSessionTest, SkipsFramesTheServerAlreadyHas) {
  auto fake = StartFake();
  ASSERT_NE(fake, nullptr);
  fake->SetLastDurableSeq("r1", 10);
  MapClient client = ConnectTo(*fake);
  auto session = IngestSession::Open(client, SessionOptions(4));
  ASSERT_TRUE(session.ok()) << session.status().ToString();
  EXPECT_EQ((*session)->last_durable_seq_at_open(), 10u);
  for (uint64_t seq = 1; seq <= 15; ++seq) ASSERT_TRUE((*session)->Send(SyntheticFrame(seq)).ok());
  ASSERT_TRUE((*session)->Finish(10.0).ok());
  EXPECT_EQ(StoredSeqs(*fake), Range(11, 15));
  EXPECT_EQ(fake->duplicates_received(), 0u);
  EXPECT_EQ((*session)->progress().frames_skipped, 10u);
}

TEST(IngestSessionTest, BadFramesFailBeforeSending) {
  FakeServerOptions options;
  options.max_points_per_frame = 50;
  auto fake = StartFake(options);
  ASSERT_NE(fake, nullptr);
  MapClient client = ConnectTo(*fake);
  auto session = IngestSession::Open(client, SessionOptions(2));
  ASSERT_TRUE(session.ok()) << session.status().ToString();
  EXPECT_EQ((*session)->max_points_per_frame(), 50u);
  const Status too_many = (*session)->Send(SyntheticFrame(1, 51));
  EXPECT_EQ(too_many.code(), StatusCode::kInvalidArgument);
  EXPECT_NE(too_many.message().find("at most 50"), std::string::npos) << too_many.ToString();
  ASSERT_TRUE((*session)->Send(SyntheticFrame(2, 10)).ok());
  const Status not_increasing = (*session)->Send(SyntheticFrame(2, 10));
  EXPECT_EQ(not_increasing.code(), StatusCode::kInvalidArgument);
  EXPECT_NE(not_increasing.message().find("seq: 2"), std::string::npos) << not_increasing.ToString();
  EXPECT_EQ((*session)->Send(SyntheticFrame(0, 10)).code(), StatusCode::kInvalidArgument);
  ASSERT_TRUE((*session)->Finish(10.0).ok());
}

TEST(IngestSessionTest, BadTokenIsUnauthenticatedAtOpen) {
  FakeServerOptions options;
  options.required_token = "right";
  auto fake = StartFake(options);
  ASSERT_NE(fake, nullptr);
  MapClient wrong = ConnectTo(*fake, "wrong");
  auto session = IngestSession::Open(wrong, SessionOptions(2));
  ASSERT_FALSE(session.ok());
  EXPECT_EQ(session.status().code(), StatusCode::kUnauthenticated) << session.status().ToString();
  MapClient right = ConnectTo(*fake, "right");
  auto accepted = IngestSession::Open(right, SessionOptions(2));
  ASSERT_TRUE(accepted.ok()) << accepted.status().ToString();
  EXPECT_EQ(fake->last_authorization(), "Bearer right");
  ASSERT_TRUE((*accepted)->Finish(5.0).ok());
}

TEST(IngestSessionTest, BadOptionsAreInvalidArguments) {
  auto fake = StartFake();
  ASSERT_NE(fake, nullptr);
  MapClient client = ConnectTo(*fake);
  IngestOptions no_robot = SessionOptions(2);
  no_robot.robot_id.clear();
  EXPECT_EQ(IngestSession::Open(client, no_robot).status().code(), StatusCode::kInvalidArgument);
  IngestOptions no_window = SessionOptions(0);
  EXPECT_EQ(IngestSession::Open(client, no_window).status().code(), StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace mapserver
