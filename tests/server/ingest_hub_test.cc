// How many threads the ingest hub gives one frame's integration (CommitThreadsFor), and the
// priority of its threads.
#include "server/ingest_hub.h"

#include <gtest/gtest.h>
#include <sys/resource.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <string>
#include <thread>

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
  auto runtime = MapRuntime::Open(runtime_options);
  ASSERT_TRUE(runtime.ok()) << runtime.status().ToString();
  NewMap map;
  map.map_id = "m";
  ASSERT_TRUE((*runtime)->CreateMap(map).ok());
  auto handle = (*runtime)->FindMap("m");
  ASSERT_TRUE(handle.ok());
  const int base = getpriority(PRIO_PROCESS, 0);
  IngestHubOptions options;
  options.thread_nice = 3;
  IngestHub hub(**runtime, options);
  ASSERT_TRUE(hub.PrepareMap(*handle).ok());  // starts the map's estimate and integrate threads
  // Both threads set their priority first thing; give them a moment to start.
  int raised = 0;
  for (int attempt = 0; attempt < 200 && raised < 2; ++attempt) {
    std::this_thread::sleep_for(std::chrono::milliseconds(10));
    raised = 0;
    for (const int nice : NiceValuesOfThisProcessThreads()) raised += nice == std::min(19, base + 3) ? 1 : 0;
  }
  EXPECT_EQ(raised, 2) << "threads at nice " << base + 3;
  // The calling thread keeps its priority.
  EXPECT_EQ(getpriority(PRIO_PROCESS, 0), base);
}

}  // namespace
}  // namespace mapserver
