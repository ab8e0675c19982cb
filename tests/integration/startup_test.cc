// Start-up behaviour of the real `mapserver` binary: help, and refusing bad configs with exit
// code 2 and a message naming the key, before anything is started.

#include <gtest/gtest.h>

#include <filesystem>
#include <string>
#include <vector>

#include "tests/integration/server_process.h"
#include "tests/testdata/testdata.h"

namespace mapserver::integration {
namespace {

class StartupTest : public ::testing::Test {
 protected:
  // Runs mapserver with `config` (JSON text) plus `extra_args`; its stdout must stay empty,
  // since nothing may start.
  RunResult RunWithConfig(const std::string& config, const std::vector<std::string>& extra_args) {
    const std::string path = temp_.File("config.json");
    EXPECT_TRUE(testdata::WriteFile(path, config).ok());
    std::vector<std::string> args = {"--config", path};
    args.insert(args.end(), extra_args.begin(), extra_args.end());
    auto result = RunProcess(BinPath("mapserver"), args, temp_.path());
    EXPECT_TRUE(result.ok()) << result.status().ToString();
    if (!result.ok()) return {};
    EXPECT_EQ(result->stdout_text, "") << "nothing may start for a bad config";
    return *result;
  }

  std::string DataDir() const { return temp_.File("data"); }

  testdata::TempDir temp_;
};

TEST_F(StartupTest, HelpExitsZeroAndDescribesEveryOption) {
  auto result = RunProcess(BinPath("mapserver"), {"--help"}, temp_.path());
  ASSERT_TRUE(result.ok()) << result.status().ToString();
  EXPECT_TRUE(result->exit.ExitedWith(0)) << result->exit.ToString();
  for (const char* option :
       {"--config", "--data-dir", "--grpc-port", "--http-port", "--log-level", "--help"}) {
    EXPECT_NE(result->stdout_text.find(option), std::string::npos) << option;
  }
  EXPECT_NE(result->stdout_text.find("mapserver listening grpc="), std::string::npos);
}

TEST_F(StartupTest, UnknownKeyExitsTwoNamingTheKey) {
  const RunResult result =
      RunWithConfig(R"({"data_dir": ")" + DataDir() + R"(", "grpc": {"port": 0, "prot": 1}})", {});
  EXPECT_TRUE(result.exit.ExitedWith(2)) << result.exit.ToString();
  EXPECT_NE(result.stderr_text.find("grpc.prot: unknown key"), std::string::npos)
      << result.stderr_text;
  EXPECT_FALSE(std::filesystem::exists(DataDir())) << "nothing may start for a bad config";
}

TEST_F(StartupTest, UnknownTopLevelKeyExitsTwo) {
  const RunResult result = RunWithConfig(R"({"grcp": {"port": 0}})", {});
  EXPECT_TRUE(result.exit.ExitedWith(2)) << result.exit.ToString();
  EXPECT_NE(result.stderr_text.find("grcp: unknown key"), std::string::npos) << result.stderr_text;
}

TEST_F(StartupTest, PortOutOfRangeExitsTwoNamingTheKey) {
  const RunResult result = RunWithConfig(R"({"grpc": {"port": 70000}})", {});
  EXPECT_TRUE(result.exit.ExitedWith(2)) << result.exit.ToString();
  EXPECT_NE(result.stderr_text.find("grpc.port: expected integer in [0, 65535], got 70000"),
            std::string::npos)
      << result.stderr_text;
}

TEST_F(StartupTest, WrongTypeExitsTwoNamingTheKey) {
  const RunResult result = RunWithConfig(R"({"http": {"port": "8080"}})", {});
  EXPECT_TRUE(result.exit.ExitedWith(2)) << result.exit.ToString();
  EXPECT_NE(result.stderr_text.find("http.port: expected integer"), std::string::npos)
      << result.stderr_text;
}

TEST_F(StartupTest, CommandLineOverrideIsValidatedLikeTheFile) {
  const RunResult result = RunWithConfig("{}", {"--grpc-port", "70000"});
  EXPECT_TRUE(result.exit.ExitedWith(2)) << result.exit.ToString();
  EXPECT_NE(result.stderr_text.find("grpc.port: expected integer in [0, 65535], got 70000"),
            std::string::npos)
      << result.stderr_text;
}

TEST_F(StartupTest, MalformedJsonExitsTwo) {
  const RunResult result = RunWithConfig(R"({"grpc": {"port": 0,}})", {});
  EXPECT_TRUE(result.exit.ExitedWith(2)) << result.exit.ToString();
  EXPECT_NE(result.stderr_text.find("invalid JSON"), std::string::npos) << result.stderr_text;
}

TEST_F(StartupTest, MissingConfigFileExitsTwo) {
  auto result =
      RunProcess(BinPath("mapserver"), {"--config", temp_.File("absent.json")}, temp_.path());
  ASSERT_TRUE(result.ok()) << result.status().ToString();
  EXPECT_TRUE(result->exit.ExitedWith(2)) << result->exit.ToString();
  EXPECT_NE(result->stderr_text.find("absent.json"), std::string::npos) << result->stderr_text;
}

TEST_F(StartupTest, UnknownOptionExitsTwo) {
  auto result = RunProcess(BinPath("mapserver"), {"--no-such-option"}, temp_.path());
  ASSERT_TRUE(result.ok()) << result.status().ToString();
  EXPECT_TRUE(result->exit.ExitedWith(2)) << result->exit.ToString();
}

TEST_F(StartupTest, CommandLineOverridesTheFile) {
  // The file asks for an impossible data_dir; --data-dir replaces it, and the server starts.
  const std::string config = TestServerConfig("/proc/cannot/create/this");
  auto server = ServerProcess::Start(temp_.path(), config, {"--data-dir", DataDir()});
  ASSERT_TRUE(server.ok()) << server.status().ToString();
  EXPECT_TRUE(std::filesystem::is_directory(DataDir()));
  auto exit = (*server)->Stop();
  ASSERT_TRUE(exit.ok()) << exit.status().ToString();
  EXPECT_TRUE(exit->ExitedWith(0)) << exit->ToString();
}

TEST_F(StartupTest, UncreatableDataDirExitsOne) {
  const std::string blocker = temp_.File("a_file");
  ASSERT_TRUE(testdata::WriteFile(blocker, "not a directory").ok());
  auto result = RunProcess(
      BinPath("mapserver"),
      {"--data-dir", blocker + "/data", "--grpc-port", "0", "--http-port", "0"}, temp_.path());
  ASSERT_TRUE(result.ok()) << result.status().ToString();
  EXPECT_TRUE(result->exit.ExitedWith(1)) << result->exit.ToString();
  EXPECT_NE(result->stderr_text.find("data_dir"), std::string::npos) << result->stderr_text;
}

TEST_F(StartupTest, TheExampleConfigIsAccepted) {
  // deploy/mapserver.example.json as it is, with free ports and a temporary data dir.
  auto example = testdata::ReadFile(MAPSERVER_SOURCE_DIR "/deploy/mapserver.example.json");
  ASSERT_TRUE(example.ok()) << example.status().ToString();
  auto server = ServerProcess::Start(
      temp_.path(), *example, {"--grpc-port", "0", "--http-port", "0", "--data-dir", DataDir()});
  ASSERT_TRUE(server.ok()) << server.status().ToString();
  auto exit = (*server)->Stop();
  ASSERT_TRUE(exit.ok()) << exit.status().ToString();
  EXPECT_TRUE(exit->ExitedWith(0)) << exit->ToString();
}

}  // namespace
}  // namespace mapserver::integration
