// A damaged write-ahead log, end to end with the real binaries and real frames: acknowledged
// frames that the restarted server no longer holds are named, not dropped in silence. The
// server's log of 20 acknowledged real kitti-tracking-0000 frames gets bytes flipped at 20 % of
// its length after a SIGKILL; the restart reports exactly the lost seqs (error log, /readyz
// detail, the mapserver_lost_acknowledged_frames metric), the robot's next session ends with
// DATA_LOSS naming them, the one after is accepted at the true last durable seq and the frames
// are sent again. With storage.on_lost_frames = "refuse" the server does not start; a data
// folder whose database was deleted while robots stay registered does not start either.
#include <gtest/gtest.h>

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <regex>
#include <string>

// Eigen-using headers before <httplib.h>: it pulls in resolv.h, whose `_res` macro breaks Eigen.
#include "tests/integration/server_process.h"
#include "tests/testdata/prometheus_text.h"
#include "tests/testdata/testdata.h"

#include <httplib.h>

namespace mapserver {
namespace {

namespace fs = std::filesystem;
using integration::BinPath;
using integration::kTestAdminToken;
using integration::RunProcess;
using integration::RunResult;
using integration::ServerProcess;
using integration::TestServerConfig;

constexpr int kFrames = 20;

std::string TrackingDir() { return testdata::DataPath("kitti-tracking-0000"); }

// A long flush interval: the frames stay in the write-ahead log (nothing is flushed to SST or
// blocks) until the kill.
std::string Config(const std::string& data_dir, const std::string& on_lost = "report") {
  return TestServerConfig(data_dir, R"("dynamics": {"estimator": "all-static"}, )"
                                    R"("storage": {"flush_interval_s": 3600, "on_lost_frames": ")" +
                                        on_lost + R"("})");
}

RunResult Mapctl(const ServerProcess& server, std::vector<std::string> args, const std::string& scratch) {
  args.push_back("--server");
  args.push_back(server.grpc_target());
  if (std::find(args.begin(), args.end(), "--token") == args.end()) {
    args.push_back("--token");
    args.push_back(kTestAdminToken);
  }
  auto result = RunProcess(BinPath("mapctl"), args, scratch, std::chrono::minutes(3));
  EXPECT_TRUE(result.ok()) << result.status().ToString();
  return result.ok() ? *result : RunResult{};
}

std::string NewestWal(const std::string& db_dir) {
  std::string newest;
  for (const auto& entry : fs::directory_iterator(db_dir)) {
    if (entry.path().extension() == ".log" && entry.path().string() > newest) newest = entry.path().string();
  }
  return newest;
}

std::string HttpGet(const ServerProcess& server, const std::string& path, int* status) {
  httplib::Client http("127.0.0.1", server.http_port());
  http.set_read_timeout(10, 0);
  auto result = http.Get(path.c_str(), {{"Authorization", std::string("Bearer ") + kTestAdminToken}});
  *status = result ? result->status : 0;
  return result ? result->body : "";
}

// Starts a server, creates the map and the robot, replays kFrames real frames (all acked),
// kills the server (SIGKILL) and flips 16 bytes at 20 % of the write-ahead log.
void AcknowledgeThenDamage(const testdata::TempDir& dir) {
  auto server = ServerProcess::Start(dir.path(), Config(dir.File("var")));
  ASSERT_TRUE(server.ok()) << server.status().message();
  ASSERT_TRUE(Mapctl(**server, {"maps", "create", "kitti"}, dir.path()).exit.ExitedWith(0));
  ASSERT_TRUE(Mapctl(**server, {"robots", "register", "car1", "--map", "kitti"}, dir.path()).exit.ExitedWith(0));
  const RunResult replay = Mapctl(**server, {"replay", TrackingDir(), "--robot", "car1", "--map", "kitti", "--count",
                                             std::to_string(kFrames), "--quiet"},
                                  dir.path());
  ASSERT_TRUE(replay.exit.ExitedWith(0)) << replay.stderr_text;
  ASSERT_NE(replay.stdout_text.find("acked " + std::to_string(kFrames)), std::string::npos) << replay.stdout_text;
  (*server)->process().Kill();
  const std::string wal = NewestWal(dir.File("var/db"));
  ASSERT_FALSE(wal.empty());
  // ~480 kB per real frame in the client's default point encoding (int16-delta-zstd).
  ASSERT_GT(fs::file_size(wal), size_t{kFrames} * 400'000) << "the frames should be in " << wal;
  std::fstream file(wal, std::ios::binary | std::ios::in | std::ios::out);
  file.seekp(static_cast<std::streamoff>(fs::file_size(wal) / 5));
  for (int i = 0; i < 16; ++i) file.put('\xa5');
}

TEST(CorruptionTest, AByteFlippedWalIsReportedAsTheLostAcknowledgedFrames) {
  const testdata::TempDir dir;
  ASSERT_NO_FATAL_FAILURE(AcknowledgeThenDamage(dir));

  auto server = ServerProcess::Start(dir.path(), Config(dir.File("var")));
  ASSERT_TRUE(server.ok()) << server.status().message();
  // The log line names the seqs.
  const std::string log = (*server)->process().Stderr();
  std::smatch match;
  ASSERT_TRUE(std::regex_search(log, match, std::regex(R"(DATA LOSS: map "kitti" robot "car1": seqs (\d+)\.\.(\d+) \((\d+) frames)")))
      << log;
  const int first_lost = std::stoi(match[1]);
  const int last_lost = std::stoi(match[2]);
  const int lost = std::stoi(match[3]);
  EXPECT_EQ(last_lost, kFrames);
  EXPECT_EQ(lost, kFrames - first_lost + 1);
  EXPECT_GT(lost, 0);
  EXPECT_LT(lost, kFrames);
  std::printf("corruption: 16 bytes flipped at 20 %% of the WAL: %d of %d acknowledged frames lost (seqs %d..%d)\n",
              lost, kFrames, first_lost, last_lost);
  // /readyz is 200 (the server serves what it has) and says what was lost; so does /metrics.
  int status = 0;
  const std::string ready = HttpGet(**server, "/readyz", &status);
  EXPECT_EQ(status, 200);
  EXPECT_NE(ready.find("DATA LOSS: map \"kitti\" robot \"car1\""), std::string::npos) << ready;
  const std::string metrics = HttpGet(**server, "/metrics", &status);
  ASSERT_EQ(status, 200);
  EXPECT_EQ(testdata::PrometheusSamples(metrics)["mapserver_lost_acknowledged_frames"], lost);

  // The robot hears it at its next session (DATA_LOSS ends the replay, it is not retried) ...
  const std::vector<std::string> resume = {"replay", TrackingDir(), "--robot", "car1", "--map", "kitti",
                                           "--count", std::to_string(kFrames), "--resume", "--quiet"};
  const RunResult told = Mapctl(**server, resume, dir.path());
  EXPECT_FALSE(told.exit.ExitedWith(0));
  EXPECT_NE(told.stderr_text.find("DATA_LOSS"), std::string::npos) << told.stderr_text;
  EXPECT_NE(told.stderr_text.find("seqs " + std::to_string(first_lost) + ".." + std::to_string(kFrames)),
            std::string::npos)
      << told.stderr_text;
  // ... and the session after is accepted: the replay resumes after the true last durable seq.
  const RunResult again = Mapctl(**server, resume, dir.path());
  ASSERT_TRUE(again.exit.ExitedWith(0)) << again.stderr_text;
  EXPECT_NE(again.stdout_text.find("skipped " + std::to_string(first_lost - 1)), std::string::npos) << again.stdout_text;
  EXPECT_EQ(HttpGet(**server, "/readyz", &status), "ready");
  ASSERT_TRUE((*server)->Stop().ok());

  // Reconciled: the next start reports nothing.
  auto restarted = ServerProcess::Start(dir.path(), Config(dir.File("var")));
  ASSERT_TRUE(restarted.ok()) << restarted.status().message();
  EXPECT_EQ((*restarted)->process().Stderr().find("DATA LOSS"), std::string::npos);
  ASSERT_TRUE((*restarted)->Stop().ok());
}

TEST(CorruptionTest, WithOnLostFramesRefuseTheServerDoesNotStart) {
  const testdata::TempDir dir;
  ASSERT_NO_FATAL_FAILURE(AcknowledgeThenDamage(dir));
  auto server = ServerProcess::Start(dir.path(), Config(dir.File("var"), "refuse"));
  ASSERT_FALSE(server.ok());
  EXPECT_NE(server.status().message().find("acknowledged frames are lost"), std::string::npos)
      << server.status().message();
  EXPECT_NE(server.status().message().find("storage.on_lost_frames"), std::string::npos) << server.status().message();
}

TEST(CorruptionTest, ADeletedDatabaseWithRobotsRegisteredIsRefused) {
  const testdata::TempDir dir;
  {
    auto server = ServerProcess::Start(dir.path(), Config(dir.File("var")));
    ASSERT_TRUE(server.ok()) << server.status().message();
    ASSERT_TRUE(Mapctl(**server, {"maps", "create", "kitti"}, dir.path()).exit.ExitedWith(0));
    ASSERT_TRUE(Mapctl(**server, {"robots", "register", "car1", "--map", "kitti"}, dir.path()).exit.ExitedWith(0));
    ASSERT_TRUE((*server)->Stop().ok());
  }
  fs::remove_all(dir.File("var/db"));
  auto server = ServerProcess::Start(dir.path(), Config(dir.File("var")));
  ASSERT_FALSE(server.ok());
  EXPECT_NE(server.status().message().find("the map database"), std::string::npos) << server.status().message();
  // The robots are in the database: what is left of it is the ledger created with it.
  EXPECT_NE(server.status().message().find("acked.ledger shows that it existed"), std::string::npos)
      << server.status().message();
}

}  // namespace
}  // namespace mapserver
