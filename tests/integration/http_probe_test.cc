// The hardening probe against the real `mapserver` binary with real data: 200 idle TCP
// connections, 50 server-sent change streams and 20 connections that trickle their request
// header one byte at a time are held open at once, and /healthz and a binary region query on
// fresh connections still answer within 100 ms (median). Then the header timeout closes the idle
// and trickling connections, and only them: the change streams stay open and keep sending.
// The map holds the first real frames of kitti-tracking-0000 (poses from OXTS), integrated with
// the all-static estimator so that the test spends its time on the HTTP front, not on inference.
#include <gtest/gtest.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include "client/map_client.h"
#include "readers/kitti_tracking.h"
#include "tests/integration/server_process.h"
#include "tests/testdata/prometheus_text.h"
#include "tests/testdata/raw_http.h"
#include "tests/testdata/testdata.h"

// After the Eigen-using headers (resolv.h's `_res` macro).
#include <httplib.h>

namespace mapserver {
namespace {

using namespace ::mapserver::client;  // the client library these tests drive

using Clock = std::chrono::steady_clock;
using integration::BinPath;
using integration::RunProcess;
using integration::ServerProcess;
using integration::WaitForMapVersion;

constexpr char kMapId[] = "kitti";
constexpr int kFrames = 5;
constexpr int kIdleConnections = 200;
constexpr int kStreams = 50;
constexpr int kTricklers = 20;
constexpr int kSamples = 10;
// Short, so that the test sees the idle and trickling connections closed within seconds; long
// enough that opening everything and taking every sample fits well inside it on a loaded
// 2-core machine (the samples must be taken while all connections are still open).
constexpr double kHeaderTimeoutS = 6.0;
// One byte per trickling connection this often: each byte arrives long before any per-read
// timeout would fire, so only a deadline on the whole header can end these connections.
constexpr auto kTrickleInterval = std::chrono::milliseconds(75);
// The region query of the probe: 10 m x 10 m x 4 m around the first pose (the map origin),
// ~25000 cells (0.8 MB packed) of the real frames: a tile of the viewer's size, not a read
// whose own cost would hide the front's (20 m x 20 m, 107000 cells, took ~80 ms unloaded).
constexpr char kRegionBox[] = "-5,-5,-2,5,5,2";

std::string Bearer() { return std::string("Bearer ") + integration::kTestViewerToken; }

double MsSince(Clock::time_point start) {
  return std::chrono::duration<double, std::milli>(Clock::now() - start).count();
}

// TestServerConfig with the header timeout of this test (its own "http" section) and the
// all-static estimator (no model inference while the frames are integrated).
std::string ProbeConfig(const std::string& data_dir) {
  char http[256];
  std::snprintf(http, sizeof(http),
                "\"http\": {\"listen_address\": \"127.0.0.1\", \"port\": 0, \"header_timeout_s\": %.1f}",
                kHeaderTimeoutS);
  return std::string("{\n  \"data_dir\": \"") + data_dir +
         "\",\n"
         "  \"grpc\": {\"listen_address\": \"127.0.0.1\", \"port\": 0, \"shutdown_grace_s\": 2.0},\n  " +
         http +
         ",\n"
         "  \"log\": {\"level\": \"info\"},\n"
         "  \"auth\": {\"admin_token\": \"" + integration::kTestAdminToken + "\", \"viewer_tokens\": [\"" +
         integration::kTestViewerToken +
         "\"]},\n"
         "  \"dynamics\": {\"estimator\": \"all-static\"}\n}\n";
}

// The map origin: the OXTS fix of the first scan, as `mapctl maps create --origin` takes it
// (the replay refuses a map whose origin is far from the data).
Geodetic FirstFix(const readers::KittiTrackingSequence& seq) {
  const readers::OxtsRecord& r = seq.oxts.at(static_cast<size_t>(seq.scan_frames.front()));
  return {r.lat_deg, r.lon_deg, r.alt_m};
}

// One GET on a fresh connection (httplib opens one per request unless keep-alive is set), with
// its wall time from connect to the last body byte.
struct Timed {
  int status = 0;
  double ms = 0.0;
  std::string body;
  std::string cell_count;  // X-Cell-Count of region answers
};
Timed TimedGet(int port, const std::string& path, const httplib::Headers& headers) {
  Timed out;
  const auto start = Clock::now();
  httplib::Client http("127.0.0.1", port);
  http.set_connection_timeout(5, 0);
  http.set_read_timeout(5, 0);
  auto answer = http.Get(path, headers);
  out.ms = MsSince(start);
  if (answer) {
    out.status = answer->status;
    out.body = std::move(answer->body);
    out.cell_count = answer->get_header_value("X-Cell-Count");
  }
  return out;
}

struct Figures {
  double median_ms = 0.0;
  double max_ms = 0.0;
};
Figures FiguresOf(std::vector<double> ms) {
  std::sort(ms.begin(), ms.end());
  Figures f;
  if (ms.empty()) return f;
  f.median_ms = ms.size() % 2 == 1 ? ms[ms.size() / 2] : 0.5 * (ms[ms.size() / 2 - 1] + ms[ms.size() / 2]);
  f.max_ms = ms.back();
  return f;
}

std::map<std::string, double> Metrics(int port) {
  const Timed answer = TimedGet(port, "/metrics", {{"Authorization", Bearer()}});
  EXPECT_EQ(answer.status, 200) << answer.body;
  return testdata::PrometheusSamples(answer.body);
}

// Connections that send their request header one byte every kTrickleInterval from one
// background thread, and note when the server has closed each (a send fails).
class Tricklers {
 public:
  Tricklers(int port, int count) {
    for (int i = 0; i < count; ++i) {
      Trickler t{testdata::RawConnection(port), Clock::now(), 0, std::nullopt};
      connected_ += t.connection.connected() ? 1 : 0;
      tricklers_.push_back(std::move(t));
    }
    thread_ = std::thread([this] { Run(); });
  }
  ~Tricklers() { Stop(); }

  int connected() const { return connected_; }
  void Stop() {
    stop_ = true;
    if (thread_.joinable()) thread_.join();
  }
  // After Stop(): seconds from connect to the first failed send, per connection (nullopt: it
  // was still open).
  std::vector<std::optional<double>> ClosedAfterS() const {
    std::vector<std::optional<double>> out;
    for (const Trickler& t : tricklers_) out.push_back(t.closed_after_s);
    return out;
  }
  // Bytes sent per connection, after Stop().
  std::vector<size_t> BytesSent() const {
    std::vector<size_t> out;
    for (const Trickler& t : tricklers_) out.push_back(t.sent);
    return out;
  }

 private:
  struct Trickler {
    testdata::RawConnection connection;
    Clock::time_point opened;
    size_t sent = 0;
    std::optional<double> closed_after_s;
  };

  // A request header that never ends: after the request line and Host, an endless header
  // value, which stays far below http.max_header_bytes in the seconds this runs.
  static char ByteAt(size_t i) {
    static const std::string kHead = "GET /healthz HTTP/1.1\r\nHost: 127.0.0.1\r\nX-Trickle: ";
    return i < kHead.size() ? kHead[i] : 'a';
  }

  void Run() {
    while (!stop_) {
      for (Trickler& t : tricklers_) {
        if (t.closed_after_s || !t.connection.connected()) continue;
        if (t.connection.Send(std::string(1, ByteAt(t.sent)))) {
          ++t.sent;
        } else {
          t.closed_after_s = std::chrono::duration<double>(Clock::now() - t.opened).count();
        }
      }
      std::this_thread::sleep_for(kTrickleInterval);
    }
  }

  std::vector<Trickler> tricklers_;  // written by the thread until Stop()
  int connected_ = 0;
  std::atomic<bool> stop_{false};
  std::thread thread_;
};

TEST(HttpProbeTest, HealthAndRegionAnswerFastBesideIdleStreamingAndTricklingConnections) {
  const auto test_start = Clock::now();
  const testdata::TempDir dir;
  const std::string tracking_dir = testdata::DataPath("kitti-tracking-0000");
  auto seq = readers::OpenKittiTrackingSequence(tracking_dir);
  ASSERT_TRUE(seq.ok()) << seq.status().ToString();

  auto server = ServerProcess::Start(dir.path(), ProbeConfig(dir.File("var")));
  ASSERT_TRUE(server.ok()) << server.status().ToString();
  const int port = (*server)->http_port();

  // The map and its frames: `mapctl replay` of the first real scans, as a robot would send them.
  {
    auto admin = MapClient::Connect((*server)->grpc_target(), integration::WithToken(integration::kTestAdminToken));
    ASSERT_TRUE(admin.ok());
    MapSpec spec;
    spec.map_id = kMapId;
    spec.origin = FirstFix(*seq);
    ASSERT_TRUE(admin->CreateMap(spec).ok());
    auto robot_token = admin->RegisterRobot("car1", kMapId, RobotRole::kMapper);
    ASSERT_TRUE(robot_token.ok()) << robot_token.status().ToString();
    auto replay = RunProcess(BinPath("mapctl"),
                             {"replay", tracking_dir, "--robot", "car1", "--map", kMapId, "--count",
                              std::to_string(kFrames), "--quiet", "--server", (*server)->grpc_target(), "--token",
                              *robot_token},
                             dir.path(), std::chrono::minutes(2));
    ASSERT_TRUE(replay.ok()) << replay.status().ToString();
    ASSERT_TRUE(replay->exit.ExitedWith(0)) << replay->stdout_text << replay->stderr_text;
    auto viewer = MapClient::Connect((*server)->grpc_target(), integration::WithToken(integration::kTestViewerToken));
    ASSERT_TRUE(viewer.ok());
    ASSERT_EQ(WaitForMapVersion(*viewer, kMapId, kFrames, std::chrono::seconds(60)), static_cast<uint64_t>(kFrames));
  }
  const httplib::Headers viewer = {{"Authorization", Bearer()}};
  const std::string region_path =
      std::string("/api/v1/maps/") + kMapId + "/region?box=" + kRegionBox + "&format=binary";

  // The same two requests on the unloaded server, for comparison in the printout.
  std::vector<double> quiet_health_ms, quiet_region_ms;
  for (int i = 0; i < kSamples; ++i) {
    quiet_health_ms.push_back(TimedGet(port, "/healthz", {}).ms);
    quiet_region_ms.push_back(TimedGet(port, region_path, viewer).ms);
  }

  // 50 change streams with the viewer token, each read until its header and the stream's
  // opening comment arrived: they are streaming, past any header deadline.
  std::vector<testdata::RawConnection> streams;
  std::vector<std::string> stream_heads;
  const std::string stream_request = std::string("GET /api/v1/maps/") + kMapId +
                                     "/changes?cells=false HTTP/1.1\r\nHost: 127.0.0.1\r\nAuthorization: " + Bearer() +
                                     "\r\n\r\n";
  for (int i = 0; i < kStreams; ++i) {
    testdata::RawConnection stream(port);
    ASSERT_TRUE(stream.connected()) << "stream " << i;
    ASSERT_TRUE(stream.Send(stream_request));
    const std::string head = stream.ReadUntil(": stream open\n\n", std::chrono::seconds(10));
    ASSERT_EQ(testdata::StatusOf(head), 200) << "stream " << i << ": " << head.substr(0, 400);
    ASSERT_NE(head.find("text/event-stream"), std::string::npos) << head.substr(0, 400);
    ASSERT_NE(head.find(": stream open"), std::string::npos) << "stream " << i << ": " << head.substr(0, 400);
    streams.push_back(std::move(stream));
    stream_heads.push_back(head);
  }
  // Each stream first catches up from version 0 (one event per block of the map), then waits
  // and sends a keep-alive comment a second later. Read up to that comment, so that no stream
  // sits on a full socket (and its write timeout) while the probe runs.
  for (int i = 0; i < kStreams; ++i) {
    const std::string caught_up = streams[static_cast<size_t>(i)].ReadUntil(": keep-alive", std::chrono::seconds(10));
    ASSERT_NE(caught_up.find(": keep-alive"), std::string::npos) << "stream " << i << " never caught up";
    // The catch-up announced the map's blocks (the frames are in it).
    EXPECT_NE((stream_heads[static_cast<size_t>(i)] + caught_up).find("event: block"), std::string::npos);
  }

  // 200 connections that send nothing, and 20 that trickle: the header deadline of all of them
  // runs from here.
  const auto idle_opened = Clock::now();
  std::vector<testdata::RawConnection> idle;
  for (int i = 0; i < kIdleConnections; ++i) {
    idle.emplace_back(port);
    ASSERT_TRUE(idle.back().connected()) << "idle connection " << i;
  }
  Tricklers tricklers(port, kTricklers);
  ASSERT_EQ(tricklers.connected(), kTricklers);

  // Every connection is in, as the server counts them (the metrics request is one more).
  const auto opened = Metrics(port);
  EXPECT_GE(opened.at("mapserver_http_connections{state=\"open\"}"), kIdleConnections + kStreams + kTricklers);
  EXPECT_GE(opened.at("mapserver_http_connections{state=\"unauthenticated\"}"), kIdleConnections + kTricklers);
  EXPECT_EQ(opened.at("mapserver_http_connections{state=\"streaming\"}"), kStreams);
  EXPECT_EQ(opened.at("mapserver_http_timeouts_total{phase=\"header\"}"), 0);

  // The probe: /healthz and the region query on fresh connections while all of them are open.
  std::vector<double> health_ms, region_ms;
  std::string region_cells;
  for (int i = 0; i < kSamples; ++i) {
    const Timed health = TimedGet(port, "/healthz", {});
    EXPECT_EQ(health.status, 200) << health.body;
    health_ms.push_back(health.ms);
    const Timed region = TimedGet(port, region_path, viewer);
    EXPECT_EQ(region.status, 200) << region.body.substr(0, 300);
    region_ms.push_back(region.ms);
    region_cells = region.cell_count;
    // A real answer: the packed cells the header announces.
    EXPECT_GT(std::atoll(region.cell_count.c_str()), 0);
    EXPECT_EQ(region.body.size(), static_cast<size_t>(std::atoll(region.cell_count.c_str())) * kPackedCellBytes);
  }
  // Still all open after the last sample: the figures were taken beside every one of them.
  const auto after_samples = Metrics(port);
  const double sampled_within_s = std::chrono::duration<double>(Clock::now() - idle_opened).count();
  EXPECT_LT(sampled_within_s, kHeaderTimeoutS) << "the samples outlasted the idle connections";
  EXPECT_GE(after_samples.at("mapserver_http_connections{state=\"open\"}"), kIdleConnections + kStreams + kTricklers);
  EXPECT_EQ(after_samples.at("mapserver_http_timeouts_total{phase=\"header\"}"), 0);

  const Figures quiet_health = FiguresOf(quiet_health_ms), quiet_region = FiguresOf(quiet_region_ms);
  const Figures health = FiguresOf(health_ms), region = FiguresOf(region_ms);
  std::printf(
      "probe (%d real frames of kitti-tracking-0000, all-static; %d samples each, fresh connections):\n"
      "  unloaded:                          /healthz median %.2f ms max %.2f ms; region (%s cells, binary) "
      "median %.2f ms max %.2f ms\n"
      "  beside %d idle + %d SSE + %d trickling (%.0f open): /healthz median %.2f ms max %.2f ms; region median "
      "%.2f ms max %.2f ms\n",
      kFrames, kSamples, quiet_health.median_ms, quiet_health.max_ms, region_cells.c_str(), quiet_region.median_ms,
      quiet_region.max_ms, kIdleConnections, kStreams, kTricklers,
      opened.at("mapserver_http_connections{state=\"open\"}"), health.median_ms, health.max_ms, region.median_ms,
      region.max_ms);
  EXPECT_LT(health.median_ms, 100.0);
  EXPECT_LT(region.median_ms, 100.0);
  // Single samples may meet a busy core on a shared CI machine, but never a stalled front.
  EXPECT_LT(health.max_ms, 1000.0);
  EXPECT_LT(region.max_ms, 1000.0);

  // Past the header deadline: the idle and the trickling connections are closed by the header
  // timeout (the trickle never let a read stall, yet the header never completed), the streams not.
  std::map<std::string, double> timed_out;
  const auto deadline = idle_opened + std::chrono::duration<double>(kHeaderTimeoutS + 10.0);
  std::this_thread::sleep_until(idle_opened + std::chrono::duration<double>(kHeaderTimeoutS));
  while (Clock::now() < deadline) {
    timed_out = Metrics(port);
    if (timed_out.at("mapserver_http_timeouts_total{phase=\"header\"}") >= kIdleConnections + kTricklers) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(200));
  }
  // A second round of sends for the tricklers that the server closed after their last one.
  std::this_thread::sleep_for(3 * kTrickleInterval);
  tricklers.Stop();
  EXPECT_GE(timed_out.at("mapserver_http_timeouts_total{phase=\"header\"}"), kIdleConnections + kTricklers);
  EXPECT_EQ(timed_out.at("mapserver_http_connections{state=\"streaming\"}"), kStreams);
  // The streams (and this metrics request) are what is left open.
  EXPECT_LE(timed_out.at("mapserver_http_connections{state=\"open\"}"), kStreams + 2);
  EXPECT_EQ(timed_out.at("mapserver_http_connections_refused_total{reason=\"evicted_unauthenticated\"}"), 0);

  const std::vector<std::optional<double>> closed_after = tricklers.ClosedAfterS();
  double first_close_s = 1e9, last_close_s = 0.0;
  for (size_t i = 0; i < closed_after.size(); ++i) {
    ASSERT_TRUE(closed_after[i].has_value()) << "trickling connection " << i << " is still open";
    first_close_s = std::min(first_close_s, *closed_after[i]);
    last_close_s = std::max(last_close_s, *closed_after[i]);
  }
  // Not before the deadline: the trickle itself is a legal (slow) client until then.
  EXPECT_GE(first_close_s, kHeaderTimeoutS - 0.5);
  const std::vector<size_t> sent = tricklers.BytesSent();
  int idle_closed = 0;
  for (testdata::RawConnection& connection : idle) idle_closed += connection.ClosedWithin(std::chrono::seconds(2)) ? 1 : 0;
  EXPECT_EQ(idle_closed, kIdleConnections);

  // The streams still live: each sends its next keep-alive comment after what it has sent so far.
  for (testdata::RawConnection& stream : streams) (void)stream.ReadUntil("\x01", std::chrono::milliseconds(0));
  int streams_alive = 0;
  for (testdata::RawConnection& stream : streams) {
    const std::string more = stream.ReadUntil(": keep-alive", std::chrono::seconds(3));
    streams_alive += more.find(": keep-alive") != std::string::npos ? 1 : 0;
  }
  EXPECT_EQ(streams_alive, kStreams);
  std::printf(
      "after the %.0f s header timeout: %.0f header timeouts, %d/%d idle connections closed, trickling ones closed "
      "after %.2f-%.2f s (%zu-%zu bytes of header sent), %.0f streams open, %d/%d still sending keep-alives; "
      "test took %.1f s\n",
      kHeaderTimeoutS, timed_out.at("mapserver_http_timeouts_total{phase=\"header\"}"), idle_closed,
      kIdleConnections, first_close_s, last_close_s, *std::min_element(sent.begin(), sent.end()),
      *std::max_element(sent.begin(), sent.end()), timed_out.at("mapserver_http_connections{state=\"streaming\"}"),
      streams_alive, kStreams, MsSince(test_start) / 1000.0);
}

}  // namespace
}  // namespace mapserver
