// The event-driven HTTP front (server/http/http_server.h) over real loopback sockets, with a
// small router of test handlers: idle, half-sent and trickling connections are cut by the
// header deadline and never hold up other requests; the connection limits (per address,
// unauthenticated with eviction of the oldest idle one) hold; bodies above the limit get 413
// before they are read; health probes answer while every worker is busy; streamed bodies arrive
// whole, piece by piece, and event streams wake on demand and send keep-alives.
#include <gtest/gtest.h>
#include <httplib.h>

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <functional>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "server/http/http_server.h"
#include "server/http/http_types.h"
#include "tests/testdata/raw_http.h"

namespace mapserver {
namespace {

using namespace std::chrono_literals;
using testdata::RawConnection;

http::Response Text(std::string body, int status = 200) {
  http::Response r;
  r.status = status;
  r.body = std::move(body);
  return r;
}

// A gate the blocking handler waits on, so a test can hold every worker busy.
struct Gate {
  std::mutex mutex;
  std::condition_variable cv;
  bool open = false;
  std::atomic<int> waiting{0};
  void Wait() {
    std::unique_lock lock(mutex);
    ++waiting;
    cv.wait(lock, [&] { return open; });
    --waiting;
  }
  void Open() {
    {
      std::lock_guard lock(mutex);
      open = true;
    }
    cv.notify_all();
  }
};

// Counts 0..n-1 in pieces of `piece` numbers each (a finite stream).
class CountingBody final : public http::StreamBody {
 public:
  CountingBody(int n, int piece) : n_(n), piece_(piece) {}
  Next Produce(std::string* out, size_t) override {
    for (int i = 0; i < piece_ && next_ < n_; ++i) *out += std::to_string(next_++) + "\n";
    ++pieces;
    return next_ < n_ ? Next::kMore : Next::kEnd;
  }
  std::atomic<int> pieces{0};

 private:
  const int n_, piece_;
  int next_ = 0;
};

// An endless event stream that sends one event per wake-up.
class WakeBody final : public http::StreamBody {
 public:
  void Start(std::function<void()> wake) override {
    std::lock_guard lock(mutex_);
    wake_ = std::move(wake);
  }
  Next Produce(std::string* out, size_t) override {
    const int due = wakes_.load();
    while (sent_ < due) *out += "data: " + std::to_string(sent_++) + "\n\n";
    return Next::kWait;
  }
  std::string KeepAlive() const override { return ": keep-alive\n\n"; }
  double keep_alive_s() const override { return 0.2; }
  void Stop() override { stopped = true; }
  void Wake() {
    ++wakes_;
    std::function<void()> wake;
    {
      std::lock_guard lock(mutex_);
      wake = wake_;
    }
    if (wake) wake();
  }
  std::atomic<bool> stopped{false};

 private:
  std::mutex mutex_;
  std::function<void()> wake_;
  std::atomic<int> wakes_{0};
  int sent_ = 0;
};

// Counters are updated just after the socket closes (the timer closes it, then the read ends):
// waits up to 2 s for `counter()` to reach `at_least`.
template <typename Counter>
uint64_t Eventually(Counter counter, uint64_t at_least) {
  const auto deadline = std::chrono::steady_clock::now() + 2s;
  while (counter() < at_least && std::chrono::steady_clock::now() < deadline) std::this_thread::sleep_for(5ms);
  return counter();
}

class HttpServerTest : public ::testing::Test {
 protected:
  void SetUp() override {
    router_.Add("GET", "/healthz", [](const http::Request&) { return Text("ok"); }, /*run_inline=*/true);
    router_.Add("GET", "/echo/{word}", [](const http::Request& r) {
      return Text(r.PathParam("word") + "|" + r.params.Get("q").value_or(""));
    });
    router_.Add("GET", "/login", [](const http::Request&) {
      http::Response r = Text("welcome");
      r.authenticated = true;
      return r;
    });
    router_.Add("GET", "/block", [this](const http::Request&) {
      gate_.Wait();
      return Text("unblocked");
    });
    router_.Add("POST", "/upload", [](const http::Request& r) { return Text(std::to_string(r.body.size())); });
    router_.Add("GET", "/count", [this](const http::Request&) {
      http::Response r;
      counting_ = std::make_shared<CountingBody>(100000, 1000);
      r.stream = counting_;
      return r;
    });
    router_.Add("GET", "/events", [this](const http::Request&) {
      http::Response r;
      r.content_type = "text/event-stream";
      events_ = std::make_shared<WakeBody>();
      r.stream = events_;
      return r;
    });
  }
  void TearDown() override {
    gate_.Open();
    if (server_ != nullptr) server_->Stop();
  }

  void Start(http::ServerOptions options) {
    auto server = http::Server::Start(options, &router_);
    ASSERT_TRUE(server.ok()) << server.status().ToString();
    server_ = std::move(*server);
  }
  int port() const { return server_->port(); }

  // GET `path` on a fresh connection; the full answer.
  std::string Get(const std::string& path, std::chrono::milliseconds timeout = 5s) {
    return testdata::RawRequest(port(), "GET " + path + " HTTP/1.1\r\nHost: x\r\nConnection: close\r\n\r\n", timeout);
  }

  http::Router router_;
  std::unique_ptr<http::Server> server_;
  Gate gate_;
  std::shared_ptr<CountingBody> counting_;
  std::shared_ptr<WakeBody> events_;
};

TEST_F(HttpServerTest, AnswersRoutesWithDecodedPathAndQuery) {
  Start({});
  const std::string answer = Get("/echo/a%2Fb?q=x%20y+z");
  EXPECT_EQ(testdata::StatusOf(answer), 200) << answer;
  EXPECT_NE(answer.find("\r\n\r\na/b|x y z"), std::string::npos) << answer;
  EXPECT_EQ(testdata::StatusOf(Get("/nothing-here")), 404);
  // A malformed escape is the client's error.
  EXPECT_EQ(testdata::StatusOf(Get("/echo/x?q=%zz")), 400);
}

TEST_F(HttpServerTest, IdleAndHalfSentConnectionsAreCutByTheHeaderDeadline) {
  http::ServerOptions options;
  options.header_timeout_s = 0.5;
  Start(options);
  RawConnection idle(port());
  RawConnection half(port());
  ASSERT_TRUE(idle.connected() && half.connected());
  ASSERT_TRUE(half.Send("GET /healthz HTTP/1.1\r\nHost: x\r\n"));
  EXPECT_TRUE(idle.ClosedWithin(3s));
  EXPECT_TRUE(half.ClosedWithin(3s));
  EXPECT_GE(Eventually([&] { return server_->stats().header_timeouts_total; }, 2), 2u);
}

TEST_F(HttpServerTest, ATricklingClientIsCutAtTheDeadlineAndNeverDelaysOthers) {
  http::ServerOptions options;
  options.header_timeout_s = 1.0;
  options.io_threads = 1;
  Start(options);
  std::vector<RawConnection> tricklers;
  for (int i = 0; i < 20; ++i) tricklers.emplace_back(port());
  const std::string request = "GET /healthz HTTP/1.1\r\nHost: x\r\nX-Pad: ";
  const auto started = std::chrono::steady_clock::now();
  bool any_open = true;
  size_t sent = 0;
  while (any_open && std::chrono::steady_clock::now() - started < 5s) {
    any_open = false;
    for (RawConnection& t : tricklers) {
      // One byte every 50 ms each: the header would take minutes.
      if (t.connected() && t.Send(std::string(1, sent < request.size() ? request[sent] : 'a'))) any_open = true;
    }
    ++sent;
    // Meanwhile a normal request is answered at once.
    const auto asked = std::chrono::steady_clock::now();
    const std::string answer = Get("/healthz", 2s);
    EXPECT_EQ(testdata::StatusOf(answer), 200);
    EXPECT_LT(std::chrono::steady_clock::now() - asked, 500ms);
    std::this_thread::sleep_for(50ms);
  }
  // Every trickler was cut (sends fail once the server has closed) after about the deadline.
  for (RawConnection& t : tricklers) EXPECT_TRUE(t.ClosedWithin(1s) || !t.Send("a"));
  EXPECT_LT(std::chrono::steady_clock::now() - started, 5s);
  EXPECT_GE(Eventually([&] { return server_->stats().header_timeouts_total; }, 20), 20u);
}

TEST_F(HttpServerTest, ConnectionsPerAddressAreLimited) {
  http::ServerOptions options;
  options.max_connections_per_address = 5;
  Start(options);
  std::vector<RawConnection> held;
  for (int i = 0; i < 5; ++i) held.emplace_back(port());
  std::this_thread::sleep_for(200ms);  // accepted and counted
  const std::string refused = Get("/healthz");
  EXPECT_EQ(testdata::StatusOf(refused), 503) << refused;
  EXPECT_NE(refused.find("max_connections_per_address"), std::string::npos) << refused;
  EXPECT_GE(server_->stats().rejected_per_address_total, 1u);
  held.clear();
  std::this_thread::sleep_for(200ms);
  EXPECT_EQ(testdata::StatusOf(Get("/healthz")), 200);
}

TEST_F(HttpServerTest, AtTheUnauthenticatedLimitTheOldestIdleConnectionMakesRoom) {
  http::ServerOptions options;
  options.max_unauthenticated_connections = 4;
  Start(options);
  // One authenticated keep-alive connection: it never counts against the limit.
  RawConnection authenticated(port());
  ASSERT_TRUE(authenticated.Send("GET /login HTTP/1.1\r\nHost: x\r\n\r\n"));
  EXPECT_NE(authenticated.ReadUntil("welcome", 2s).find("welcome"), std::string::npos);
  std::vector<RawConnection> idle;
  for (int i = 0; i < 4; ++i) {
    idle.emplace_back(port());
    std::this_thread::sleep_for(50ms);  // in accept order
  }
  // A newcomer is served: the oldest idle connection was closed for it.
  EXPECT_EQ(testdata::StatusOf(Get("/healthz")), 200);
  EXPECT_TRUE(idle[0].ClosedWithin(2s));
  EXPECT_FALSE(idle[3].ClosedWithin(200ms));
  EXPECT_GE(server_->stats().evicted_unauthenticated_total, 1u);
  // The authenticated connection is still open and usable.
  ASSERT_TRUE(authenticated.Send("GET /echo/still HTTP/1.1\r\nHost: x\r\n\r\n"));
  EXPECT_NE(authenticated.ReadUntil("still|", 2s).find("still|"), std::string::npos);
}

TEST_F(HttpServerTest, ABodyAboveTheLimitIsRefusedBeforeItIsRead) {
  http::ServerOptions options;
  options.max_body_bytes = 1000;
  Start(options);
  // Only the header is sent: the 413 must come without the announced megabyte.
  RawConnection client(port());
  ASSERT_TRUE(client.Send("POST /upload HTTP/1.1\r\nHost: x\r\nContent-Length: 1000000\r\n\r\n"));
  const std::string answer = client.ReadUntil("}}", 3s);
  EXPECT_EQ(testdata::StatusOf(answer), 413) << answer;
  EXPECT_NE(answer.find("http.max_body_bytes"), std::string::npos) << answer;
  const std::string small =
      testdata::RawRequest(port(), "POST /upload HTTP/1.1\r\nHost: x\r\nContent-Length: 5\r\nConnection: close\r\n\r\nhello", 3s);
  EXPECT_NE(small.find("\r\n\r\n5"), std::string::npos) << small;
}

TEST_F(HttpServerTest, ASlowBodyIsCutByTheBodyDeadline) {
  http::ServerOptions options;
  options.body_timeout_s = 0.5;
  Start(options);
  RawConnection client(port());
  ASSERT_TRUE(client.Send("POST /upload HTTP/1.1\r\nHost: x\r\nContent-Length: 10\r\n\r\nabc"));
  EXPECT_TRUE(client.ClosedWithin(3s));
  EXPECT_GE(Eventually([&] { return server_->stats().body_timeouts_total; }, 1), 1u);
}

TEST_F(HttpServerTest, HealthAnswersWhileEveryWorkerIsBusyAndAFullQueueGets503) {
  http::ServerOptions options;
  options.workers = 2;
  options.max_queued_requests = 2;
  Start(options);
  std::vector<std::thread> blocked;
  std::vector<std::string> answers(4);
  const auto wait_for = [](const std::function<bool()>& done) {
    const auto deadline = std::chrono::steady_clock::now() + 10s;
    while (!done() && std::chrono::steady_clock::now() < deadline) std::this_thread::sleep_for(5ms);
    return done();
  };
  // Two requests hold the workers, then two wait in the queue.
  for (int i = 0; i < 2; ++i) blocked.emplace_back([this, i, &answers] { answers[i] = Get("/block", 10s); });
  ASSERT_TRUE(wait_for([&] { return gate_.waiting.load() == 2; }));
  for (int i = 2; i < 4; ++i) blocked.emplace_back([this, i, &answers] { answers[i] = Get("/block", 10s); });
  ASSERT_TRUE(wait_for([&] { return server_->stats().queued_requests == 2; }));
  const auto asked = std::chrono::steady_clock::now();
  EXPECT_EQ(testdata::StatusOf(Get("/healthz")), 200);
  EXPECT_LT(std::chrono::steady_clock::now() - asked, 500ms);
  // Workers busy, queue full: an answer at once instead of an unbounded wait.
  const std::string busy = Get("/echo/x");
  EXPECT_EQ(testdata::StatusOf(busy), 503) << busy;
  EXPECT_GE(server_->stats().busy_rejections_total, 1u);
  gate_.Open();
  for (std::thread& t : blocked) t.join();
  for (const std::string& answer : answers) EXPECT_EQ(testdata::StatusOf(answer), 200) << answer;
}

TEST_F(HttpServerTest, AStreamedBodyArrivesWholeInPieces) {
  Start({});
  httplib::Client client("127.0.0.1", port());
  auto result = client.Get("/count");
  ASSERT_TRUE(result) << httplib::to_string(result.error());
  EXPECT_EQ(result->status, 200);
  EXPECT_EQ(result->get_header_value("Transfer-Encoding"), "chunked");
  std::string expected;
  for (int i = 0; i < 100000; ++i) expected += std::to_string(i) + "\n";
  EXPECT_EQ(result->body, expected);
  EXPECT_EQ(counting_->pieces.load(), 100);
  // The connection stays usable after a finite stream.
  auto again = client.Get("/echo/after");
  ASSERT_TRUE(again);
  EXPECT_EQ(again->body, "after|");
}

TEST_F(HttpServerTest, AnEventStreamWakesOnDemandSendsKeepAlivesAndStopsWhenTheClientGoes) {
  Start({});
  RawConnection client(port());
  ASSERT_TRUE(client.Send("GET /events HTTP/1.1\r\nHost: x\r\n\r\n"));
  const std::string head = client.ReadUntil("\r\n\r\n", 2s);
  ASSERT_EQ(testdata::StatusOf(head), 200) << head;
  ASSERT_NE(events_, nullptr);
  // Silence: keep-alive comments every 0.2 s.
  EXPECT_NE(client.ReadUntil(": keep-alive", 2s).find(": keep-alive"), std::string::npos);
  for (int i = 0; i < 3; ++i) {
    events_->Wake();
    const std::string marker = "data: " + std::to_string(i);
    EXPECT_NE(client.ReadUntil(marker, 2s).find(marker), std::string::npos) << marker;
  }
  EXPECT_EQ(server_->stats().streams_open, 1u);
  client.Close();
  const auto deadline = std::chrono::steady_clock::now() + 3s;
  while (!events_->stopped && std::chrono::steady_clock::now() < deadline) std::this_thread::sleep_for(10ms);
  EXPECT_TRUE(events_->stopped);
  EXPECT_EQ(server_->stats().streams_open, 0u);
}

TEST_F(HttpServerTest, StopEndsOpenStreamsAndIdleConnections) {
  Start({});
  RawConnection idle(port());
  RawConnection stream(port());
  ASSERT_TRUE(stream.Send("GET /events HTTP/1.1\r\nHost: x\r\n\r\n"));
  ASSERT_EQ(testdata::StatusOf(stream.ReadUntil("\r\n\r\n", 2s)), 200);
  const auto started = std::chrono::steady_clock::now();
  server_->Stop();
  EXPECT_LT(std::chrono::steady_clock::now() - started, 3s);
  EXPECT_TRUE(idle.ClosedWithin(1s));
  EXPECT_TRUE(stream.ClosedWithin(1s));
  EXPECT_TRUE(events_->stopped);
}

TEST_F(HttpServerTest, UnusableTlsFilesAreRefusedNamingTheFile) {
  http::ServerOptions options;
  options.tls_cert_file = "/nonexistent/cert.pem";
  options.tls_key_file = "/nonexistent/key.pem";
  auto server = http::Server::Start(options, &router_);
  ASSERT_FALSE(server.ok());
  EXPECT_EQ(server.status().code(), StatusCode::kFailedPrecondition);
  EXPECT_NE(server.status().message().find("tls.cert_file /nonexistent/cert.pem"), std::string::npos)
      << server.status().message();
}

TEST(HttpTargetTest, ParsesPathAndQueryAndRefusesBadEscapes) {
  auto parsed = http::ParseTarget("/a%20b/c?x=1&y=%41+B&flag&x=2");
  ASSERT_TRUE(parsed.ok());
  EXPECT_EQ(parsed->path, "/a b/c");
  EXPECT_EQ(parsed->raw_path, "/a%20b/c");
  EXPECT_EQ(parsed->params.Count("x"), 2u);
  EXPECT_EQ(parsed->params.Get("y").value_or(""), "A B");
  EXPECT_TRUE(parsed->params.Has("flag"));
  EXPECT_FALSE(http::ParseTarget("/a%2").ok());
  EXPECT_FALSE(http::ParseTarget("/a?b=%g0").ok());
  EXPECT_FALSE(http::ParseTarget("a/b").ok());
}

TEST(HttpRouterTest, MatchesLiteralAndParameterSegments) {
  http::Router router;
  router.Add("GET", "/maps/{map_id}/region", [](const http::Request&) { return Text("region"); });
  router.Add("GET", "/maps/{map_id}", [](const http::Request&) { return Text("map"); });
  auto region = router.Find("GET", "/maps/m%2F1/region");
  ASSERT_NE(region.handler, nullptr);
  EXPECT_EQ(region.path_params.at("map_id"), "m/1");
  EXPECT_NE(router.Find("GET", "/maps/m").handler, nullptr);
  EXPECT_EQ(router.Find("POST", "/maps/m").handler, nullptr);
  EXPECT_EQ(router.Find("GET", "/maps//region").handler, nullptr);
  EXPECT_EQ(router.Find("GET", "/maps/m/region/x").handler, nullptr);
}

}  // namespace
}  // namespace mapserver
