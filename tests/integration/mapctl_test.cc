// The real `mapctl` binary against a real server, and against nothing.

#include <gtest/gtest.h>

#include <memory>
#include <string>

#include "tests/integration/server_process.h"
#include "tests/testdata/testdata.h"

namespace mapserver::integration {
namespace {

TEST(MapctlTest, HelpExitsZeroAndDescribesTheOptions) {
  testdata::TempDir temp;
  auto top = RunProcess(BinPath("mapctl"), {"--help"}, temp.path());
  ASSERT_TRUE(top.ok()) << top.status().ToString();
  EXPECT_TRUE(top->exit.ExitedWith(0)) << top->exit.ToString();
  for (const char* text : {"--server", "--token", "--timeout-s", "health", "127.0.0.1:50051"}) {
    EXPECT_NE(top->stdout_text.find(text), std::string::npos) << text;
  }

  auto health = RunProcess(BinPath("mapctl"), {"health", "--help"}, temp.path());
  ASSERT_TRUE(health.ok()) << health.status().ToString();
  EXPECT_TRUE(health->exit.ExitedWith(0)) << health->exit.ToString();
  EXPECT_NE(health->stdout_text.find("--service"), std::string::npos) << health->stdout_text;
  EXPECT_NE(health->stdout_text.find("SERVING"), std::string::npos) << health->stdout_text;
}

TEST(MapctlTest, WithoutSubcommandExitsTwo) {
  testdata::TempDir temp;
  auto result = RunProcess(BinPath("mapctl"), {}, temp.path());
  ASSERT_TRUE(result.ok()) << result.status().ToString();
  EXPECT_TRUE(result->exit.ExitedWith(2)) << result->exit.ToString();
}

TEST(MapctlTest, BadTimeoutExitsTwo) {
  testdata::TempDir temp;
  auto result = RunProcess(BinPath("mapctl"), {"--timeout-s", "0", "health"}, temp.path());
  ASSERT_TRUE(result.ok()) << result.status().ToString();
  EXPECT_TRUE(result->exit.ExitedWith(2)) << result->exit.ToString();
  EXPECT_NE(result->stderr_text.find("--timeout-s"), std::string::npos) << result->stderr_text;
}

TEST(MapctlTest, HealthAgainstAClosedPortFails) {
  testdata::TempDir temp;
  auto port = UnusedLocalPort();
  ASSERT_TRUE(port.ok()) << port.status().ToString();
  auto result =
      RunProcess(BinPath("mapctl"),
                 {"--server", "127.0.0.1:" + std::to_string(*port), "--timeout-s", "5", "health"},
                 temp.path());
  ASSERT_TRUE(result.ok()) << result.status().ToString();
  EXPECT_TRUE(result->exit.exited) << result->exit.ToString();
  EXPECT_NE(result->exit.code, 0);
  EXPECT_EQ(result->stdout_text.find("SERVING"), std::string::npos) << result->stdout_text;
  EXPECT_NE(result->stderr_text.find("UNAVAILABLE"), std::string::npos) << result->stderr_text;
}

class MapctlAgainstServerTest : public ::testing::Test {
 protected:
  void SetUp() override {
    auto server = ServerProcess::Start(temp_.path(), TestServerConfig(temp_.File("data")));
    ASSERT_TRUE(server.ok()) << server.status().ToString();
    server_ = std::move(*server);
  }
  void TearDown() override {
    if (server_ != nullptr) server_->process().Kill();
  }

  testdata::TempDir temp_;
  std::unique_ptr<ServerProcess> server_;
};

TEST_F(MapctlAgainstServerTest, HealthPrintsServingAndExitsZero) {
  auto result =
      RunProcess(BinPath("mapctl"), {"--server", server_->grpc_target(), "health"}, temp_.path());
  ASSERT_TRUE(result.ok()) << result.status().ToString();
  EXPECT_TRUE(result->exit.ExitedWith(0)) << result->exit.ToString() << result->stderr_text;
  EXPECT_EQ(result->stdout_text, "SERVING\n");
}

TEST_F(MapctlAgainstServerTest, HealthOfOneServiceWithGlobalOptionsAfterTheSubcommand) {
  auto result = RunProcess(BinPath("mapctl"),
                           {"health", "--service", "mapserver.v1.IngestService", "--server",
                            server_->grpc_target(), "--token", "secret"},
                           temp_.path());
  ASSERT_TRUE(result.ok()) << result.status().ToString();
  EXPECT_TRUE(result->exit.ExitedWith(0)) << result->exit.ToString() << result->stderr_text;
  EXPECT_EQ(result->stdout_text, "SERVING\n");
}

TEST_F(MapctlAgainstServerTest, HealthOfAnUnknownServiceExitsOne) {
  auto result = RunProcess(
      BinPath("mapctl"),
      {"--server", server_->grpc_target(), "health", "--service", "mapserver.v1.NoSuchService"},
      temp_.path());
  ASSERT_TRUE(result.ok()) << result.status().ToString();
  EXPECT_TRUE(result->exit.ExitedWith(1)) << result->exit.ToString();
  EXPECT_EQ(result->stdout_text, "SERVICE_UNKNOWN\n");
}

}  // namespace
}  // namespace mapserver::integration
