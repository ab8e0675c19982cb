// How many threads the ingest hub gives one frame's integration (CommitThreadsFor).
#include "server/ingest_hub.h"

#include <gtest/gtest.h>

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

}  // namespace
}  // namespace mapserver
