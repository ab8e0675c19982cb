// IngestSession against the fake server over loopback: flow control, resume without
// duplicates, rejections, skipping durable frames, argument and connection errors, the
// reconnect schedule (capped exponential backoff bounded by a total time) and outlasting a
// server that is down for longer than the old five attempts, SessionAccepted's limits and origin.

#include "client/ingest_session.h"

#include <gtest/gtest.h>

#include <chrono>
#include <cstring>
#include <memory>
#include <optional>
#include <set>
#include <string>
#include <thread>
#include <utility>
#include <vector>

#include "client/reconnect_backoff.h"
#include "common/point_codec.h"
#include "tests/client/fake_map_server.h"

namespace mapserver {
namespace {

using namespace ::mapserver::client;  // the client library these tests drive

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

// A robot that asks for float32 sends today's 16-byte records, byte for byte, with the
// encoding fields unset (what an older server expects).
TEST(IngestSessionTest, Float32EncodingSendsThePointsExactly) {
  auto fake = StartFake();
  ASSERT_NE(fake, nullptr);
  MapClient client = ConnectTo(*fake);
  IngestOptions options = SessionOptions(4);
  options.point_encoding = *PointEncodingOfName("float32");
  auto session = IngestSession::Open(client, options);
  ASSERT_TRUE(session.ok()) << session.status().ToString();
  IngestFrame frame = SyntheticFrame(1, 9);
  const std::vector<PointXYZI> points = frame.scan.points_sensor;
  ASSERT_TRUE((*session)->Send(std::move(frame)).ok());
  ASSERT_TRUE((*session)->Finish(10.0).ok());
  const auto stored = fake->stored_frames();
  ASSERT_EQ(stored.size(), 1u);
  EXPECT_EQ(stored[0].point_encoding(), v1::POINT_ENCODING_FLOAT32);
  EXPECT_EQ(stored[0].points_compression(), v1::POINT_COMPRESSION_NONE);
  EXPECT_EQ(stored[0].point_step_m(), 0.f);
  EXPECT_EQ(stored[0].intensity_step(), 0.f);
  ASSERT_EQ(stored[0].points().size(), 9u * 16u);
  EXPECT_EQ(std::memcmp(stored[0].points().data(), points.data(), 9 * 16), 0);
}

TEST(IngestSessionTest, BadPointEncodingIsRefusedAtOpenAndUnencodableFramesAtSend) {
  auto fake = StartFake();
  ASSERT_NE(fake, nullptr);
  MapClient client = ConnectTo(*fake);
  IngestOptions options = SessionOptions(4);
  options.point_encoding.zstd_level = 42;
  auto refused = IngestSession::Open(client, options);
  ASSERT_FALSE(refused.ok());
  EXPECT_EQ(refused.status().code(), StatusCode::kInvalidArgument);
  EXPECT_NE(refused.status().message().find("zstd_level"), std::string::npos) << refused.status().message();

  auto session = IngestSession::Open(client, SessionOptions(4));
  ASSERT_TRUE(session.ok()) << session.status().ToString();
  IngestFrame frame = SyntheticFrame(1, 5);
  frame.scan.points_sensor[3].intensity = -1.f;  // int16 records hold intensities >= 0 only
  const Status sent = (*session)->Send(std::move(frame));
  EXPECT_EQ(sent.code(), StatusCode::kInvalidArgument);
  EXPECT_NE(sent.message().find("frame seq 1: points[3]"), std::string::npos) << sent.message();
  ASSERT_TRUE((*session)->Finish(10.0).ok());
  EXPECT_TRUE(fake->stored_frames().empty());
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
  // The default encoding: int16 records, delta coded, in one zstd frame.
  EXPECT_EQ(stored[0].point_encoding(), v1::POINT_ENCODING_INT16_DELTA);
  EXPECT_EQ(stored[0].points_compression(), v1::POINT_COMPRESSION_ZSTD);
  EXPECT_FLOAT_EQ(stored[0].point_step_m(), 0.004f);
  StatusOr<std::vector<PointXYZI>> decoded =
      DecodePoints({stored[0].points(), PointLayout::kInt16Delta, PointCompression::kZstd, stored[0].point_step_m(),
                    stored[0].intensity_step()},
                   7);
  ASSERT_TRUE(decoded.ok()) << decoded.status().ToString();
  for (size_t i = 0; i < points.size(); ++i) {
    EXPECT_NEAR((*decoded)[i].x, points[i].x, 0.002f + 1e-5f) << i;
    EXPECT_NEAR((*decoded)[i].y, points[i].y, 0.002f + 1e-5f) << i;
    EXPECT_NEAR((*decoded)[i].z, points[i].z, 0.002f + 1e-5f) << i;
    EXPECT_NEAR((*decoded)[i].intensity, points[i].intensity, 0.5f * stored[0].intensity_step() + 1e-6f) << i;
  }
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

double SecondsBetween(std::chrono::steady_clock::time_point a,
                      std::chrono::steady_clock::time_point b) {
  return std::chrono::duration<double>(b - a).count();
}

// Sends frames 1..n (stopping at the first error) and finishes; the first error or Finish's.
Status SendAll(IngestSession* session, uint64_t n, double finish_timeout_s = 30.0) {
  for (uint64_t seq = 1; seq <= n; ++seq) {
    if (Status sent = session->Send(SyntheticFrame(seq)); !sent.ok()) return sent;
  }
  return session->Finish(finish_timeout_s);
}

TEST(ReconnectBackoffTest, DelaysDoubleUpToTheCapAndTheLastAttemptComesAtTheTotal) {
  ReconnectPolicy policy;
  policy.first_delay_s = 0.2;
  policy.max_delay_s = 10.0;
  policy.jitter = 0.0;
  policy.total_s = 30.0;
  ReconnectBackoff backoff(policy, 1);
  // 0.2 0.4 0.8 1.6 3.2 6.4 10 (cap): attempts at 0.2 0.6 1.4 3.0 6.2 12.6 22.6 s, then the
  // budget has 7.4 s left: the last attempt waits only that long, at exactly 30 s.
  const std::vector<double> expected = {0.2, 0.4, 0.8, 1.6, 3.2, 6.4, 10.0, 7.4};
  double elapsed_s = 0.0;
  for (size_t k = 0; k < expected.size(); ++k) {
    const std::optional<double> delay_s = backoff.NextDelayS(elapsed_s);
    ASSERT_TRUE(delay_s.has_value()) << "attempt " << k + 1;
    EXPECT_NEAR(*delay_s, expected[k], 1e-9) << "attempt " << k + 1;
    elapsed_s += *delay_s;
  }
  EXPECT_NEAR(elapsed_s, 30.0, 1e-9);
  EXPECT_FALSE(backoff.NextDelayS(elapsed_s).has_value());
  EXPECT_EQ(backoff.attempts(), 8);
}

TEST(ReconnectBackoffTest, JitterStaysWithinItsBandAndVaries) {
  ReconnectPolicy policy;
  policy.first_delay_s = 1.0;
  policy.max_delay_s = 1.0;
  policy.jitter = 0.1;
  policy.total_s = 1e6;
  ReconnectBackoff backoff(policy, 42);
  std::set<double> seen;
  for (int k = 0; k < 200; ++k) {
    const std::optional<double> delay_s = backoff.NextDelayS(0.0);
    ASSERT_TRUE(delay_s.has_value());
    EXPECT_GE(*delay_s, 0.9);
    EXPECT_LE(*delay_s, 1.1);
    seen.insert(*delay_s);
  }
  EXPECT_GT(seen.size(), 150u);  // not one fixed factor
}

TEST(ReconnectBackoffTest, ZeroTotalMeansNoAttemptAndBadPoliciesNameTheirField) {
  ReconnectPolicy none;
  none.total_s = 0.0;
  ReconnectBackoff backoff(none, 1);
  EXPECT_FALSE(backoff.NextDelayS(0.0).has_value());
  ReconnectPolicy bad;
  bad.max_delay_s = 0.1;  // below first_delay_s 0.2
  EXPECT_NE(ValidateReconnectPolicy(bad).message().find("reconnect_max_delay_s"), std::string::npos);
  bad = ReconnectPolicy{};
  bad.jitter = 0.7;
  EXPECT_NE(ValidateReconnectPolicy(bad).message().find("reconnect_jitter"), std::string::npos);
  bad = ReconnectPolicy{};
  bad.total_s = -1.0;
  EXPECT_NE(ValidateReconnectPolicy(bad).message().find("reconnect_total_s"), std::string::npos);
  EXPECT_TRUE(ValidateReconnectPolicy(ReconnectPolicy{}).ok());
}

// A server that stays away: the attempts follow the schedule and stop at the total, with the
// server's last error and how long it tried.
TEST(IngestSessionTest, ReconnectAttemptsFollowTheBackoffAndStopAtTheTotal) {
  FakeServerOptions options;
  options.drop_after_stored = 2;
  options.refuse_sessions_after_drop_s = 1e6;
  auto fake = StartFake(options);
  ASSERT_NE(fake, nullptr);
  MapClient client = ConnectTo(*fake);
  IngestOptions session_options = SessionOptions(1);
  session_options.reconnect_delay_s = 0.1;
  session_options.reconnect_max_delay_s = 0.4;
  session_options.reconnect_jitter = 0.0;
  session_options.reconnect_total_s = 1.5;
  auto session = IngestSession::Open(client, session_options);
  ASSERT_TRUE(session.ok()) << session.status().ToString();
  const Status status = SendAll(session->get(), 5);
  const auto gave_up = std::chrono::steady_clock::now();
  EXPECT_EQ(status.code(), StatusCode::kUnavailable) << status.ToString();
  // Attempts 0.1, 0.3, 0.7, 1.1 s after the break, and the last one moved up to 1.5 s.
  EXPECT_NE(status.message().find("gave up after 5 reconnect attempts"), std::string::npos)
      << status.ToString();
  EXPECT_NE(status.message().find("fake: restarting"), std::string::npos) << status.ToString();
  const auto calls = fake->ingest_call_times();
  ASSERT_EQ(calls.size(), 6u);  // the first session and five attempts
  EXPECT_EQ(fake->sessions_refused(), 5);
  const auto dropped = fake->drop_time();
  ASSERT_TRUE(dropped.has_value());
  const std::vector<double> after_drop_s = {0.1, 0.3, 0.7, 1.1, 1.5};
  for (size_t k = 0; k < after_drop_s.size(); ++k) {
    const double at_s = SecondsBetween(*dropped, calls[k + 1]);
    // Each failed attempt takes a few ms and the machine may be busy: late, never early.
    EXPECT_GE(at_s, after_drop_s[k] - 0.01) << "attempt " << k + 1;
    EXPECT_LE(at_s, after_drop_s[k] + 0.25) << "attempt " << k + 1;
  }
  const double tried_s = SecondsBetween(*dropped, gave_up);
  EXPECT_GE(tried_s, 1.5);
  EXPECT_LT(tried_s, 1.5 + 0.8);
}

TEST(IngestSessionTest, AnAttemptCapStopsEarlier) {
  FakeServerOptions options;
  options.drop_after_stored = 1;
  options.refuse_sessions_after_drop_s = 1e6;
  auto fake = StartFake(options);
  ASSERT_NE(fake, nullptr);
  MapClient client = ConnectTo(*fake);
  IngestOptions session_options = SessionOptions(1);
  session_options.reconnect_jitter = 0.0;
  session_options.max_reconnects = 2;
  auto session = IngestSession::Open(client, session_options);
  ASSERT_TRUE(session.ok()) << session.status().ToString();
  const Status status = SendAll(session->get(), 3);
  EXPECT_EQ(status.code(), StatusCode::kUnavailable) << status.ToString();
  EXPECT_NE(status.message().find("gave up after 2 reconnect attempts"), std::string::npos)
      << status.ToString();
  EXPECT_EQ(fake->sessions_refused(), 2);
}

// The old client gave up after 5 attempts within 0.2 * (1 + ... + 5) = 3 s; a server that is
// away for 4 s is now outlasted, and the frames still arrive exactly once.
TEST(IngestSessionTest, OutlastsAnOutageLongerThanTheOldFiveAttempts) {
  FakeServerOptions options;
  options.drop_after_stored = 4;
  options.withhold_acks_before_drop = 2;
  options.refuse_sessions_after_drop_s = 4.0;
  auto fake = StartFake(options);
  ASSERT_NE(fake, nullptr);
  MapClient client = ConnectTo(*fake);
  IngestOptions session_options = SessionOptions(3);
  session_options.reconnect_delay_s = 0.2;  // the old first delay, and the default
  auto session = IngestSession::Open(client, session_options);
  ASSERT_TRUE(session.ok()) << session.status().ToString();
  const Status status = SendAll(session->get(), 12);
  ASSERT_TRUE(status.ok()) << status.ToString();
  EXPECT_EQ(StoredSeqs(*fake), Range(1, 12));
  EXPECT_EQ(fake->duplicates_received(), 0u);
  for (const auto& [seq, count] : fake->received_counts()) EXPECT_EQ(count, 1) << "seq " << seq;
  // The attempts at 0.2, 0.6, 1.4 and 3.0 s after the drop are refused, the one at 6.2 s is
  // accepted (the old client's fifth and last attempt came at 3.0 s).
  EXPECT_GE(fake->sessions_refused(), 4);
  EXPECT_EQ((*session)->progress().reconnects, 1u);
  const auto calls = fake->ingest_call_times();
  const auto dropped = fake->drop_time();
  ASSERT_TRUE(dropped.has_value());
  EXPECT_GT(SecondsBetween(*dropped, calls.back()), 4.0);
}

// A real stop of the listening server (connections refused, as while a server restarts) and a
// restart on the same port: the session reconnects on its own schedule and resumes.
TEST(IngestSessionTest, OutlastsAServerThatStopsAndRestartsOnTheSamePort) {
  FakeServerOptions options;
  options.ack_delay_ms = 20;
  auto fake = StartFake(options);
  ASSERT_NE(fake, nullptr);
  MapClient client = ConnectTo(*fake);
  IngestOptions session_options = SessionOptions(2);
  session_options.reconnect_delay_s = 0.2;
  session_options.reconnect_max_delay_s = 0.5;
  session_options.reconnect_jitter = 0.0;
  auto session = IngestSession::Open(client, session_options);
  ASSERT_TRUE(session.ok()) << session.status().ToString();
  constexpr uint64_t kFrames = 30;
  std::chrono::steady_clock::time_point restarted_at;
  std::thread outage([&] {
    while (fake->stored_frames().size() < 10) std::this_thread::sleep_for(std::chrono::milliseconds(5));
    fake->Stop();
    std::this_thread::sleep_for(std::chrono::milliseconds(3500));
    EXPECT_TRUE(fake->Restart().ok());
    restarted_at = std::chrono::steady_clock::now();
  });
  const Status status = SendAll(session->get(), kFrames, 60.0);
  outage.join();
  ASSERT_TRUE(status.ok()) << status.ToString();
  // Attempts at 0.2, 0.6, 1.1, 1.6, ... 3.1, 3.6 s after the stop: the one at 3.6 s reaches the
  // server that is back since 3.5 s; nothing (e.g. gRPC's own connection backoff) holds it up.
  std::optional<double> first_call_after_restart_s;
  for (const auto& call : fake->ingest_call_times()) {
    if (call >= restarted_at) {
      first_call_after_restart_s = SecondsBetween(restarted_at, call);
      break;
    }
  }
  ASSERT_TRUE(first_call_after_restart_s.has_value());
  EXPECT_LT(*first_call_after_restart_s, 0.7);
  EXPECT_EQ(StoredSeqs(*fake), Range(1, kFrames));
  EXPECT_EQ(fake->duplicates_received(), 0u);
  EXPECT_GE((*session)->progress().reconnects, 1u);
  EXPECT_EQ((*session)->progress().frames_acked, kFrames);
}

// Errors that a new stream would get again end the session at once: no reconnect attempt.
TEST(IngestSessionTest, NonRetryableErrorsEndAtOnceWithoutReconnecting) {
  const std::vector<std::pair<grpc::StatusCode, StatusCode>> codes = {
      {grpc::StatusCode::UNAUTHENTICATED, StatusCode::kUnauthenticated},
      {grpc::StatusCode::PERMISSION_DENIED, StatusCode::kPermissionDenied},
      {grpc::StatusCode::NOT_FOUND, StatusCode::kNotFound},
      {grpc::StatusCode::INVALID_ARGUMENT, StatusCode::kInvalidArgument},
      {grpc::StatusCode::DATA_LOSS, StatusCode::kDataLoss},
      {grpc::StatusCode::FAILED_PRECONDITION, StatusCode::kFailedPrecondition},
  };
  for (const auto& [grpc_code, code] : codes) {
    FakeServerOptions options;
    options.drop_after_stored = 2;
    options.drop_code = grpc_code;
    auto fake = StartFake(options);
    ASSERT_NE(fake, nullptr);
    MapClient client = ConnectTo(*fake);
    auto session = IngestSession::Open(client, SessionOptions(1));
    ASSERT_TRUE(session.ok()) << session.status().ToString();
    const auto start = std::chrono::steady_clock::now();
    const Status status = SendAll(session->get(), 5);
    EXPECT_EQ(status.code(), code) << status.ToString();
    EXPECT_NE(status.message().find("fake: stream dropped"), std::string::npos) << status.ToString();
    EXPECT_EQ(fake->ingest_call_times().size(), 1u) << status.ToString();
    EXPECT_EQ((*session)->progress().reconnects, 0u);
    EXPECT_LT(SecondsBetween(start, std::chrono::steady_clock::now()), 2.0);
  }
}

TEST(IngestSessionTest, SessionAcceptedLimitsAndOriginAreExposedAndTooLargeFramesRefused) {
  FakeServerOptions options;
  v1::GeodeticPoint origin;
  origin.set_lat_deg(49.011);
  origin.set_lon_deg(8.423);
  origin.set_alt_m(112.5);
  options.map_origin = origin;
  options.max_message_bytes = 4000;
  options.max_frames_per_s = 12.5;
  auto fake = StartFake(options);
  ASSERT_NE(fake, nullptr);
  MapClient client = ConnectTo(*fake);
  // float32: the frames' sizes below are 16 bytes per point (compressed they would fit).
  IngestOptions float32 = SessionOptions(2);
  float32.point_encoding = *PointEncodingOfName("float32");
  auto session = IngestSession::Open(client, float32);
  ASSERT_TRUE(session.ok()) << session.status().ToString();
  ASSERT_TRUE((*session)->map_origin().has_value());
  EXPECT_DOUBLE_EQ((*session)->map_origin()->lat_deg, 49.011);
  EXPECT_DOUBLE_EQ((*session)->map_origin()->lon_deg, 8.423);
  EXPECT_DOUBLE_EQ((*session)->map_origin()->alt_m, 112.5);
  EXPECT_EQ((*session)->max_message_bytes(), 4000u);
  EXPECT_DOUBLE_EQ((*session)->max_frames_per_s(), 12.5);
  // 300 points are 4800 bytes of points alone: refused before sending, naming the limit.
  const Status too_large = (*session)->Send(SyntheticFrame(1, 300));
  EXPECT_EQ(too_large.code(), StatusCode::kInvalidArgument) << too_large.ToString();
  EXPECT_NE(too_large.message().find("max_message_bytes"), std::string::npos) << too_large.ToString();
  ASSERT_TRUE((*session)->Send(SyntheticFrame(2, 100)).ok());
  ASSERT_TRUE((*session)->Finish(10.0).ok());
  EXPECT_EQ(StoredSeqs(*fake), Range(2, 2));

  // A map without an origin: none is reported.
  auto plain = StartFake();
  ASSERT_NE(plain, nullptr);
  MapClient plain_client = ConnectTo(*plain);
  auto plain_session = IngestSession::Open(plain_client, SessionOptions(2));
  ASSERT_TRUE(plain_session.ok());
  EXPECT_FALSE((*plain_session)->map_origin().has_value());
  EXPECT_EQ((*plain_session)->max_message_bytes(), 0u);
  ASSERT_TRUE((*plain_session)->Finish(5.0).ok());
}

TEST(IngestSessionTest, BadReconnectOptionsAreInvalidArguments) {
  auto fake = StartFake();
  ASSERT_NE(fake, nullptr);
  MapClient client = ConnectTo(*fake);
  IngestOptions negative_total = SessionOptions(2);
  negative_total.reconnect_total_s = -1.0;
  auto opened = IngestSession::Open(client, negative_total);
  ASSERT_FALSE(opened.ok());
  EXPECT_NE(opened.status().message().find("reconnect_total_s"), std::string::npos);
  IngestOptions negative_cap = SessionOptions(2);
  negative_cap.max_reconnects = -3;
  opened = IngestSession::Open(client, negative_cap);
  ASSERT_FALSE(opened.ok());
  EXPECT_NE(opened.status().message().find("max_reconnects"), std::string::npos);
}

}  // namespace
}  // namespace mapserver
