// The README's run command (deploy/run-demo.sh) on a machine without the real data: it starts
// mapserver, writes and replays the SYNTHETIC street scene, says so, and leaves the server
// serving the map to a viewer token; SIGTERM stops it and the server with it.
#include <gtest/gtest.h>
#include <stdlib.h>

#include <chrono>
#include <fstream>
#include <sstream>
#include <thread>
#include <string>

#include "tests/integration/server_process.h"
#include "tests/testdata/testdata.h"

// After the Eigen-using headers (resolv.h's `_res` macro).
#include <httplib.h>
#include <nlohmann/json.hpp>

namespace mapserver::integration {
namespace {

TEST(RunDemoTest, WithoutRealDataTheSyntheticSceneIsReplayedAndServed) {
  const testdata::TempDir dir;
  auto grpc_port = UnusedLocalPort();
  auto http_port = UnusedLocalPort();
  ASSERT_TRUE(grpc_port.ok() && http_port.ok());
  ASSERT_NE(*grpc_port, *http_port);
  // The child inherits these: no shared data, its own data dir and ports.
  setenv("MAPSERVER_DATA_DIR", dir.File("no-data-here").c_str(), 1);
  setenv("MAPSERVER_DEMO_DATA_DIR", dir.File("var").c_str(), 1);
  setenv("MAPSERVER_GRPC_PORT", std::to_string(*grpc_port).c_str(), 1);
  setenv("MAPSERVER_HTTP_PORT", std::to_string(*http_port).c_str(), 1);
  auto demo = ChildProcess::Start("/bin/bash", {MAPSERVER_SOURCE_DIR "/deploy/run-demo.sh"}, dir.File("demo.err"));
  ASSERT_TRUE(demo.ok()) << demo.status().ToString();

  std::string transcript;
  bool said_synthetic = false;
  bool served = false;
  const auto deadline = std::chrono::steady_clock::now() + std::chrono::minutes(8);
  while (!served && std::chrono::steady_clock::now() < deadline) {
    auto line = (*demo)->ReadLine(std::chrono::seconds(30));
    if (!line.ok()) {
      if (line.status().code() == StatusCode::kDeadlineExceeded) continue;
      break;
    }
    transcript += *line + "\n";
    said_synthetic |= line->find("SYNTHETIC") != std::string::npos;
    served |= line->find("web viewer: http://127.0.0.1:" + std::to_string(*http_port) + "/") != std::string::npos;
  }
  ASSERT_TRUE(served) << transcript << (*demo)->Stderr();
  EXPECT_TRUE(said_synthetic) << transcript;

  std::ifstream token_file(dir.File("var/viewer.token"));
  std::string token;
  token_file >> token;
  ASSERT_EQ(token.size(), 32u);
  httplib::Client http("127.0.0.1", *http_port);
  const httplib::Headers auth = {{"Authorization", "Bearer " + token}};
  auto map = http.Get("/api/v1/maps/demo", auth);
  ASSERT_TRUE(map && map->status == 200) << (map ? map->body : "no answer");
  // Every one of the 60 synthetic scans is integrated (the replay waits for its acks; the map
  // version counts commits).
  uint64_t version = 0;
  const auto wait_until = std::chrono::steady_clock::now() + std::chrono::seconds(120);
  while (std::chrono::steady_clock::now() < wait_until) {
    auto answer = http.Get("/api/v1/maps/demo", auth);
    if (answer && answer->status == 200) version = nlohmann::json::parse(answer->body)["map_version"].get<uint64_t>();
    if (version >= 60) break;
    std::this_thread::sleep_for(std::chrono::milliseconds(200));
  }
  EXPECT_EQ(version, 60u);
  auto region = http.Get("/api/v1/maps/demo/region?box=-50,-20,-5,150,20,15&max_cells=10", auth);
  ASSERT_TRUE(region && region->status == 200) << (region ? region->body : "no answer");
  EXPECT_EQ(nlohmann::json::parse(region->body)["count"].get<int>(), 10);

  ASSERT_TRUE((*demo)->Signal(SIGTERM).ok());
  auto exit = (*demo)->Wait(std::chrono::seconds(30));
  ASSERT_TRUE(exit.ok()) << exit.status().ToString();
  // The server went down with the script: its port is free again.
  EXPECT_FALSE(http.Get("/healthz"));
}

}  // namespace
}  // namespace mapserver::integration
