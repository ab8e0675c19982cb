// What the JetStream storage adds to the semantics every implementation shares (storage_test.cc):
// two nodes on one stream and one set of buckets, any map id, a server restart, an unreachable
// server. Real nats-server.
#include "storage/jetstream_map_store.h"
#include "storage/jetstream_scan_log.h"
#include "storage/jetstream_common.h"

#include <gtest/gtest.h>
#include <nats/nats.h>

// GCC 12 reports a false -Wrestrict inside std::operator+(const char*, std::string&&) when
// inlined (GCC bug 105329).
#pragma GCC diagnostic ignored "-Wrestrict"

#include <sys/mount.h>
#include <sys/statvfs.h>

#include <atomic>
#include <cerrno>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <map>
#include <set>
#include <thread>

#include "tests/testdata/nats_server.h"
#include "tests/testdata/testdata.h"

namespace mapserver::storage {
namespace {

template <typename T>
std::unique_ptr<T> MustConnectAs(const testdata::NatsServer& server) {
  JetStreamOptions options;
  options.url = server.url();
  auto connected = T::Connect(options);
  EXPECT_TRUE(connected.ok()) << connected.status().ToString();
  return connected.ok() ? std::move(*connected) : nullptr;
}

std::unique_ptr<JetStreamScanLog> MustConnect(const testdata::NatsServer& server) {
  return MustConnectAs<JetStreamScanLog>(server);
}

std::vector<std::string> ReplayText(ScanLog& log, std::string_view map) {
  std::vector<std::string> out;
  const Status s = log.Replay(map, 0, [&](const LogRecord& r) {
    out.push_back(std::to_string(r.position) + ":" + r.frame.robot_id + "#" + std::to_string(r.frame.seq) + "=" +
                  std::string(r.bytes));
    return true;
  });
  EXPECT_TRUE(s.ok()) << s.ToString();
  return out;
}

TEST(JetStreamScanLogTest, TwoNodesShareOneLogAndEachFrameIsStoredOnce) {
  testdata::TempDir dir;
  auto server = testdata::NatsServer::Start(dir.File("nats"));
  ASSERT_TRUE(server.ok()) << server.status().ToString();
  auto a = MustConnect(**server), b = MustConnect(**server);
  ASSERT_TRUE(a && b);
  // The same robots append through both nodes at once (a robot reconnecting to another node).
  constexpr int kRobots = 4, kFrames = 30;
  std::vector<std::thread> threads;
  std::mutex mutex;
  std::map<std::pair<int, uint64_t>, std::set<LogPosition>> positions_of;  // frame -> positions answered
  size_t duplicates = 0;
  for (int r = 0; r < kRobots; ++r) {
    for (ScanLog* node : {static_cast<ScanLog*>(a.get()), static_cast<ScanLog*>(b.get())}) {
      threads.emplace_back([&, r, node] {
        for (uint64_t seq = 1; seq <= kFrames; ++seq) {
          // As a robot does, a frame refused as UNAVAILABLE (a request that timed out on a busy
          // host) is sent again.
          StatusOr<AppendResult> appended = UnavailableError("not sent");
          for (int attempt = 0; attempt < 5 && appended.status().code() == StatusCode::kUnavailable; ++attempt) {
            appended = AppendAndWait(*node, "shared", {"robot" + std::to_string(r), seq}, "f" + std::to_string(seq));
          }
          ASSERT_TRUE(appended.ok()) << appended.status().ToString();
          std::lock_guard lock(mutex);
          duplicates += appended->duplicate ? 1 : 0;
          positions_of[{r, seq}].insert(appended->position);
        }
      });
    }
  }
  for (auto& t : threads) t.join();
  // Every frame once (both sends of it answered with one position), at dense positions; of the
  // two sends at least one a duplicate.
  ASSERT_EQ(positions_of.size(), size_t{kRobots * kFrames});
  std::set<LogPosition> positions;
  for (const auto& [frame, at] : positions_of) {
    EXPECT_EQ(at.size(), 1u) << "robot" << frame.first << " seq " << frame.second << " stored more than once";
    positions.insert(at.begin(), at.end());
  }
  ASSERT_EQ(positions.size(), size_t{kRobots * kFrames});
  EXPECT_EQ(*positions.begin(), 1u);
  EXPECT_EQ(*positions.rbegin(), LogPosition{kRobots * kFrames});
  EXPECT_GE(duplicates, size_t{kRobots * kFrames});
  EXPECT_EQ(ReplayText(*a, "shared"), ReplayText(*b, "shared"));
  EXPECT_EQ(*b->LastPosition("shared"), LogPosition{kRobots * kFrames});
  for (int r = 0; r < kRobots; ++r) EXPECT_EQ(a->LastFor("shared", "robot" + std::to_string(r))->value(), uint64_t{kFrames});
  // A frame resent to the other node is a duplicate with the original's position.
  auto first = AppendAndWait(*a, "shared", {"late", 1}, "x");
  ASSERT_TRUE(first.ok());
  auto again = AppendAndWait(*b, "shared", {"late", 1}, "x");
  ASSERT_TRUE(again.ok());
  EXPECT_TRUE(again->duplicate);
  EXPECT_EQ(again->position, first->position);
  // A release by one node is seen by the other.
  ASSERT_TRUE(a->Release("shared", 60).ok());
  EXPECT_EQ(ReplayText(*b, "shared").size(), size_t{kRobots * kFrames + 1 - 60});
}

TEST(JetStreamScanLogTest, AnyMapAndRobotIdAndTheLogSurvivesAServerRestart) {
  testdata::TempDir dir;
  const std::string long_map(255, 'm');
  const std::string odd_map = std::string("a.b*c>d e/\x01\xff", 12);
  const std::string odd_robot = std::string("r.*> \x00z", 7);
  std::vector<std::string> before_long, before_odd;
  {
    auto server = testdata::NatsServer::Start(dir.File("nats"));
    ASSERT_TRUE(server.ok()) << server.status().ToString();
    auto log = MustConnect(**server);
    ASSERT_NE(log, nullptr);
    for (uint64_t seq = 1; seq <= 3; ++seq) {
      ASSERT_TRUE(AppendAndWait(*log, long_map, {"r", seq}, "long " + std::to_string(seq)).ok());
      ASSERT_TRUE(AppendAndWait(*log, odd_map, {odd_robot, 10 * seq}, "odd").ok());
    }
    before_long = ReplayText(*log, long_map);
    before_odd = ReplayText(*log, odd_map);
    ASSERT_EQ(before_long.size(), 3u);
    ASSERT_EQ(before_odd.size(), 3u);
    EXPECT_EQ(before_odd[0], "1:" + odd_robot + "#10=odd");
    ASSERT_TRUE(log->Release(odd_map, 2).ok());
  }  // the server stops (SIGTERM); its store stays
  auto server = testdata::NatsServer::Start(dir.File("nats"));
  ASSERT_TRUE(server.ok()) << server.status().ToString();
  auto log = MustConnect(**server);
  ASSERT_NE(log, nullptr);
  EXPECT_EQ(ReplayText(*log, long_map), before_long);
  EXPECT_EQ(ReplayText(*log, odd_map), std::vector<std::string>{before_odd[2]});
  EXPECT_EQ(log->LastFor(odd_map, odd_robot)->value(), 30u);
  // The skipped seqs and the released frames are remembered after the restart.
  auto skipped = AppendAndWait(*log, odd_map, {odd_robot, 15}, "late");
  ASSERT_FALSE(skipped.ok());
  EXPECT_EQ(skipped.status().code(), StatusCode::kInvalidArgument);
  auto released = AppendAndWait(*log, odd_map, {odd_robot, 10}, "odd");
  ASSERT_TRUE(released.ok());
  EXPECT_TRUE(released->duplicate);
  EXPECT_EQ(released->position, 0u);
  EXPECT_EQ(AppendAndWait(*log, odd_map, {odd_robot, 31}, "next")->position, 4u);
}

// What one node stores, another reads, and both still after the server restarted; two nodes
// registering robots at once keep both's.
TEST(JetStreamMapStoreTest, NodesShareMapsBlocksCheckpointsAndRobotsAcrossARestart) {
  testdata::TempDir dir;
  const std::string big_checkpoint(1300 * 1024, 'c');  // three parts
  {
    auto server = testdata::NatsServer::Start(dir.File("nats"));
    ASSERT_TRUE(server.ok()) << server.status().ToString();
    auto a = MustConnectAs<JetStreamMapStore>(**server), b = MustConnectAs<JetStreamMapStore>(**server);
    ASSERT_TRUE(a && b);
    ASSERT_TRUE(a->CreateMap({"city", "City", "meta"}).ok());
    EXPECT_EQ(b->CreateMap({"city", "again", ""}).code(), StatusCode::kAlreadyExists);
    std::vector<BlockWrite> writes;
    for (int32_t x = -2; x <= 2; ++x) writes.push_back(BlockWrite{{x, 0, -1}, std::nullopt, 5, 50, "block " + std::to_string(x)});
    ASSERT_TRUE(a->PutBatch("city", writes, {5, 5, 50}, std::vector<RobotCheckpoint>{{"r1", big_checkpoint}}).ok());
    EXPECT_EQ(*b->GetCounters("city"), (MapCounters{5, 5, 50}));
    EXPECT_EQ((*b->Get("city", {-2, 0, -1}))->bytes, "block -2");
    ASSERT_TRUE(a->Put("city", BlockWrite{{0, 0, -1}, 5, 6, 60, "newer"}).ok());
    // The map's writer is the node holding its lease: the other's writes are refused.
    const Status refused = b->Put("city", BlockWrite{{0, 0, -1}, 6, 7, 60, "from b"});
    EXPECT_EQ(refused.code(), StatusCode::kFailedPrecondition);
    EXPECT_NE(refused.message().find("is written by node"), std::string::npos) << refused.message();
    EXPECT_EQ((*b->Get("city", {0, 0, -1}))->bytes, "newer");

    auto ra = MustConnectAs<JetStreamRobotStore>(**server), rb = MustConnectAs<JetStreamRobotStore>(**server);
    ASSERT_TRUE(ra && rb);
    std::thread ta([&] {
      for (int i = 0; i < 20; ++i) EXPECT_TRUE(ra->Put({"city", "a" + std::to_string(i), "va"}).ok()) << i;
    });
    std::thread tb([&] {
      for (int i = 0; i < 20; ++i) EXPECT_TRUE(rb->Put({"city", "b" + std::to_string(i), "vb"}).ok()) << i;
    });
    ta.join();
    tb.join();
    EXPECT_EQ(ra->List()->size(), 40u);
  }
  auto server = testdata::NatsServer::Start(dir.File("nats"));
  ASSERT_TRUE(server.ok()) << server.status().ToString();
  auto store = MustConnectAs<JetStreamMapStore>(**server);
  auto robots = MustConnectAs<JetStreamRobotStore>(**server);
  ASSERT_TRUE(store && robots);
  EXPECT_EQ(store->GetMap("city")->name, "City");
  EXPECT_EQ(*store->GetCounters("city"), (MapCounters{5, 5, 50}));
  EXPECT_EQ((*store->Get("city", {0, 0, -1}))->bytes, "newer");
  EXPECT_EQ(*store->Checkpoints("city"), (std::vector<RobotCheckpoint>{{"r1", big_checkpoint}}));
  std::vector<uint64_t> versions;
  ASSERT_TRUE(store->Changes("city", 5, [&](const StoredBlock& blk) {
    versions.push_back(blk.version);
    return true;
  }).ok());
  EXPECT_EQ(versions, std::vector<uint64_t>{6});
  EXPECT_EQ(robots->List()->size(), 40u);
  ASSERT_TRUE(store->DeleteMap("city").ok());
  EXPECT_EQ(store->GetMap("city").status().code(), StatusCode::kNotFound);
  ASSERT_TRUE(store->CreateMap({"city", "City 2", ""}).ok());  // the same id again starts empty
  EXPECT_FALSE(store->Get("city", {0, 0, -1})->has_value());
  EXPECT_TRUE(store->Checkpoints("city")->empty());
}

// A reader's Changes since the counters it last read (the cluster refresh) reads only the bucket's
// messages after them, and answers what a node that never read the counters answers by reading
// every block: the newer blocks, a block written twice once, in version order.
TEST(JetStreamMapStoreTest, ChangesSinceCountersAReaderReadGiveWhatAFullReadGives) {
  testdata::TempDir dir;
  auto server = testdata::NatsServer::Start(dir.File("nats"));
  ASSERT_TRUE(server.ok()) << server.status().ToString();
  auto writer = MustConnectAs<JetStreamMapStore>(**server), reader = MustConnectAs<JetStreamMapStore>(**server);
  ASSERT_TRUE(writer && reader);
  ASSERT_TRUE(writer->CreateMap({"m", "m", ""}).ok());
  const auto block = [](int32_t x, uint64_t version) {
    return BlockWrite{{x, 0, 0}, std::nullopt, version, version, "block " + std::to_string(x) + " v" + std::to_string(version)};
  };
  std::vector<BlockWrite> first;
  for (int32_t x = 0; x < 40; ++x) first.push_back(block(x, 1 + static_cast<uint64_t>(x) % 5));
  ASSERT_TRUE(writer->PutBatch("m", first, {5, 5, 5}).ok());
  EXPECT_EQ(reader->GetCounters("m")->version, 5u);  // the reader's copy is at version 5
  // The next flushes: blocks 3 and 7 changed, then 7 again and 41 new.
  std::vector<BlockWrite> second{BlockWrite{{3, 0, 0}, 4, 6, 6, "block 3 v6"}, BlockWrite{{7, 0, 0}, 3, 8, 8, "block 7 v8"}};
  ASSERT_TRUE(writer->PutBatch("m", second, {8, 8, 8}).ok());
  std::vector<BlockWrite> third{BlockWrite{{7, 0, 0}, 8, 9, 9, "block 7 v9"}, block(41, 10)};
  ASSERT_TRUE(writer->PutBatch("m", third, {10, 10, 10}).ok());
  const auto changes = [](JetStreamMapStore& store, uint64_t since) {
    std::vector<std::string> out;
    EXPECT_TRUE(store.Changes("m", since, [&](const StoredBlock& b) {
      out.push_back(b.bytes + " @" + std::to_string(b.version));
      return true;
    }).ok());
    return out;
  };
  const std::vector<std::string> expected{"block 3 v6 @6", "block 7 v9 @9", "block 41 v10 @10"};
  EXPECT_EQ(changes(*reader, 5), expected) << "read after the counters of version 5";
  auto fresh = MustConnectAs<JetStreamMapStore>(**server);  // never read the counters: reads every block
  ASSERT_TRUE(fresh);
  EXPECT_EQ(changes(*fresh, 5), expected);
  EXPECT_EQ(reader->GetCounters("m")->version, 10u);
  EXPECT_TRUE(changes(*reader, 10).empty());
  // A version the reader never read the counters at is answered by reading every block.
  EXPECT_EQ(changes(*reader, 8), (std::vector<std::string>{"block 7 v9 @9", "block 41 v10 @10"}));
  // Another node deletes the map and makes it again: its bucket's revisions start anew, below
  // the counters the reader read before, and are not taken for a server that lags.
  ASSERT_TRUE(writer->DeleteMap("m").ok());
  ASSERT_TRUE(writer->CreateMap({"m", "m", ""}).ok());
  ASSERT_TRUE(writer->PutBatch("m", std::vector<BlockWrite>{block(1, 1)}, {1, 1, 1}).ok());
  EXPECT_EQ(reader->GetCounters("m")->version, 1u);
  EXPECT_EQ(changes(*reader, 0), (std::vector<std::string>{"block 1 v1 @1"}));
  EXPECT_TRUE(changes(*reader, 1).empty());
}

// Every bucket's gets go to its stream's leader: a direct get may be answered by a replica that
// lags, and a node loading a map from one would hold older blocks under newer counters. A bucket
// made elsewhere with direct gets (as the NATS client makes them) is switched when opened.
TEST(JetStreamMapStoreTest, BucketsAreReadFromTheirStreamLeaderOnly) {
  testdata::TempDir dir;
  auto server = testdata::NatsServer::Start(dir.File("nats"));
  ASSERT_TRUE(server.ok()) << server.status().ToString();
  natsConnection* nc = nullptr;
  ASSERT_EQ(natsConnection_ConnectTo(&nc, (*server)->url().c_str()), NATS_OK);
  jsCtx* js = nullptr;
  ASSERT_EQ(natsConnection_JetStream(&js, nc, nullptr), NATS_OK);
  const auto allows_direct = [&](const char* stream) {
    jsStreamInfo* info = nullptr;
    EXPECT_EQ(js_GetStreamInfo(&info, js, stream, nullptr, nullptr), NATS_OK) << stream;
    const bool direct = info != nullptr && info->Config->AllowDirect;
    jsStreamInfo_Destroy(info);
    return direct;
  };
  kvConfig cfg;
  kvConfig_Init(&cfg);
  cfg.Bucket = "MAPSTORE_MAPS";
  kvStore* made_elsewhere = nullptr;
  ASSERT_EQ(js_CreateKeyValue(&made_elsewhere, js, &cfg), NATS_OK);
  kvStore_Destroy(made_elsewhere);
  ASSERT_TRUE(allows_direct("KV_MAPSTORE_MAPS"));

  auto store = MustConnectAs<JetStreamMapStore>(**server);
  auto robots = MustConnectAs<JetStreamRobotStore>(**server);
  ASSERT_TRUE(store && robots);
  ASSERT_TRUE(store->CreateMap({"m", "M", ""}).ok());
  std::vector<BlockWrite> writes;
  for (int32_t x = 0; x < 30; ++x) writes.push_back(BlockWrite{{x, 0, 0}, std::nullopt, 1, 1, "b" + std::to_string(x)});
  ASSERT_TRUE(store->PutBatch("m", writes, {1, 1, 1}).ok());
  ASSERT_TRUE(robots->Put({"m", "r", "v"}).ok());
  jsStreamNamesList* names = nullptr;
  ASSERT_EQ(js_StreamNames(&names, js, nullptr, nullptr), NATS_OK);
  int buckets = 0;
  for (int i = 0; i < names->Count; ++i) {
    if (std::string_view(names->List[i]).substr(0, 3) != "KV_") continue;
    ++buckets;
    EXPECT_FALSE(allows_direct(names->List[i])) << names->List[i];
  }
  jsStreamNamesList_Destroy(names);
  EXPECT_GE(buckets, 4) << "maps, leases, robots and the map's blocks";
  // The leader's key listing finds every block and the map.
  size_t scanned = 0;
  ASSERT_TRUE(store->ScanRegion("m", BlockBox{{0, 0, 0}, {100, 0, 0}}, [&](const StoredBlock&) {
    ++scanned;
    return true;
  }).ok());
  EXPECT_EQ(scanned, 30u);
  EXPECT_EQ(store->ListMaps()->size(), 1u);
  jsCtx_Destroy(js);
  natsConnection_Destroy(nc);
}

// A log at its byte limit refuses new frames (nothing stored, nothing acknowledged) and keeps
// every one it holds; once they are released the refused frame is accepted.
TEST(JetStreamScanLogTest, AFullLogRefusesFramesUntilReleasedAndDropsNone) {
  testdata::TempDir dir;
  auto server = testdata::NatsServer::Start(dir.File("nats"));
  ASSERT_TRUE(server.ok()) << server.status().ToString();
  JetStreamOptions options;
  options.url = (*server)->url();
  options.max_log_bytes = 64 << 10;
  auto log = JetStreamScanLog::Connect(options);
  ASSERT_TRUE(log.ok()) << log.status().ToString();
  const std::string frame(10 << 10, 'f');
  uint64_t seq = 1;
  StatusOr<AppendResult> refused = AppendResult{};
  for (; seq <= 20; ++seq) {
    refused = AppendAndWait(**log, "m", {"r", seq}, frame);
    if (!refused.ok()) break;
  }
  ASSERT_FALSE(refused.ok()) << "20 frames of 10 kB fit a 64 kB log";
  EXPECT_EQ(refused.status().code(), StatusCode::kResourceExhausted);
  EXPECT_NE(refused.status().message().find("is full"), std::string::npos) << refused.status().message();
  const uint64_t stored = seq - 1;
  EXPECT_GE(stored, 3u);
  EXPECT_EQ((*log)->LastFor("m", "r")->value(), stored);
  EXPECT_EQ(ReplayText(**log, "m").size(), stored);  // every held frame is still there
  ASSERT_TRUE((*log)->Release("m", stored).ok());
  auto again = AppendAndWait(**log, "m", {"r", seq}, frame);
  ASSERT_TRUE(again.ok()) << again.status().ToString();
  EXPECT_FALSE(again->duplicate);
  EXPECT_EQ(again->position, stored + 1);
}

// One writer per map: a second node is refused while the first holds the lease; once the first
// stops renewing (paused) past the TTL the second takes over with a newer epoch, and the paused
// one, still believing it owns the map, can overwrite neither blocks nor counters; when it
// resumes it finds its lease lost. A lease released on close is free at once.
TEST(JetStreamMapStoreTest, OneWriterPerMapAndAPausedOwnerCannotOverwriteItsSuccessor) {
  testdata::TempDir dir;
  auto server = testdata::NatsServer::Start(dir.File("nats"));
  ASSERT_TRUE(server.ok()) << server.status().ToString();
  const auto connect = [&](const std::string& node) {
    JetStreamOptions options;
    options.url = (*server)->url();
    options.node_id = node;
    options.lease_ttl_s = 3;
    auto store = JetStreamMapStore::Connect(options);
    EXPECT_TRUE(store.ok()) << store.status().ToString();
    return store.ok() ? std::move(*store) : nullptr;
  };
  auto a = connect("node-a"), b = connect("node-b");
  ASSERT_TRUE(a && b);
  ASSERT_TRUE(a->CreateMap({"m", "M", ""}).ok());
  const auto write = [](uint64_t version, const std::string& bytes) {
    return BlockWrite{{1, 2, 3}, std::nullopt, version, version, bytes};
  };
  ASSERT_TRUE(a->PutBatch("m", std::vector<BlockWrite>{write(1, "a1")}, {1, 1, 1}).ok());
  std::this_thread::sleep_for(std::chrono::seconds(4));  // past the TTL: a renews, keeps it
  const Status held = b->Put("m", write(2, "b2"));
  EXPECT_EQ(held.code(), StatusCode::kFailedPrecondition);
  EXPECT_NE(held.message().find("node-a"), std::string::npos) << held.message();

  a->PauseLeaseRenewalForTest(true);
  Status taken = held;
  for (int i = 0; i < 50 && !taken.ok(); ++i) {  // the lease expires within about a TTL
    std::this_thread::sleep_for(std::chrono::milliseconds(200));
    taken = b->PutBatch("m", std::vector<BlockWrite>{write(2, "b2")}, {2, 2, 2});
  }
  ASSERT_TRUE(taken.ok()) << taken.ToString();
  // a still thinks it owns the map: the fencing token refuses it.
  const Status stale_block = a->Put("m", write(3, "a3"));
  EXPECT_EQ(stale_block.code(), StatusCode::kFailedPrecondition);
  EXPECT_NE(stale_block.message().find("newer owner"), std::string::npos) << stale_block.message();
  EXPECT_EQ(a->PutBatch("m", {}, {3, 3, 3}).code(), StatusCode::kFailedPrecondition);  // the counters
  EXPECT_EQ((*a->Get("m", {1, 2, 3}))->bytes, "b2");
  EXPECT_EQ(*a->GetCounters("m"), (MapCounters{2, 2, 2}));
  a->PauseLeaseRenewalForTest(false);
  Status lost = Status::Ok();
  for (int i = 0; i < 50; ++i) {  // its next renewal finds the lease taken
    std::this_thread::sleep_for(std::chrono::milliseconds(200));
    lost = a->Put("m", write(4, "a4"));
    if (lost.ok() || lost.message().find("lost its write lease") != std::string::npos) break;
  }
  EXPECT_NE(lost.message().find("lost its write lease"), std::string::npos) << lost.ToString();
  // ClaimWriter says the same: b writes (with the epoch its blocks carry), a is a reader naming b.
  auto b_claim = b->ClaimWriter("m");
  ASSERT_TRUE(b_claim.ok()) << b_claim.status().ToString();
  EXPECT_TRUE(b_claim->writer);
  auto a_claim = a->ClaimWriter("m");
  ASSERT_TRUE(a_claim.ok()) << a_claim.status().ToString();
  EXPECT_FALSE(a_claim->writer);
  EXPECT_EQ(a_claim->holder, "node-b");
  // b closes and releases its lease: a third node may write at once.
  b.reset();
  auto c = connect("node-c");
  ASSERT_NE(c, nullptr);
  auto c_claim = c->ClaimWriter("m");
  ASSERT_TRUE(c_claim.ok()) << c_claim.status().ToString();
  EXPECT_TRUE(c_claim->writer);
  EXPECT_GT(c_claim->epoch, b_claim->epoch);  // fencing tokens only grow
  EXPECT_TRUE(c->Put("m", write(5, "c5")).ok());
  // Once c is gone too, a (which had lost its lease) may claim the map again, newer still.
  c.reset();
  a_claim = a->ClaimWriter("m");
  ASSERT_TRUE(a_claim.ok()) << a_claim.status().ToString();
  EXPECT_TRUE(a_claim->writer);
  EXPECT_GT(a_claim->epoch, c_claim->epoch);
  EXPECT_TRUE(a->Put("m", write(6, "a6")).ok());

  // a pauses past its lease and nobody takes the map meanwhile. Its first claim after that says
  // it lost the map, and its writes (a flush of its old copy under way) stay refused; only the
  // next claim, once it stopped writing, takes the lease again, under a newer epoch.
  a->PauseLeaseRenewalForTest(true);
  std::this_thread::sleep_for(std::chrono::seconds(4));
  a->PauseLeaseRenewalForTest(false);
  Status expired = Status::Ok();
  for (int i = 0; i < 50; ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(200));
    expired = a->Put("m", write(7, "a7"));
    if (!expired.ok()) break;
  }
  EXPECT_NE(expired.message().find("lost its write lease"), std::string::npos) << expired.ToString();
  auto lost_claim = a->ClaimWriter("m");
  ASSERT_TRUE(lost_claim.ok()) << lost_claim.status().ToString();
  EXPECT_FALSE(lost_claim->writer);
  EXPECT_EQ(a->Put("m", write(7, "a7")).code(), StatusCode::kFailedPrecondition);
  auto again = a->ClaimWriter("m");
  ASSERT_TRUE(again.ok()) << again.status().ToString();
  EXPECT_TRUE(again->writer);
  EXPECT_GT(again->epoch, a_claim->epoch);
  EXPECT_TRUE(a->Put("m", write(7, "a7")).ok());
}

// Options for a 3-server test cluster: every stream and bucket on all three, 2 s requests.
JetStreamOptions ThreeReplicaOptions(const std::vector<std::unique_ptr<testdata::NatsServer>>& cluster) {
  JetStreamOptions options;
  options.url = testdata::NatsServer::UrlsOf(cluster);
  options.replicas = 3;
  options.request_timeout_s = 2;
  return options;
}

// Which server (n<i>) leads the stream whose name starts with `prefix`; -1 if none is found.
int StreamLeaderIndex(const std::string& urls, const std::string& prefix) {
  natsConnection* nc = nullptr;
  if (natsConnection_ConnectTo(&nc, urls.c_str()) != NATS_OK) return -1;
  jsCtx* js = nullptr;
  int leader = -1;
  jsStreamNamesList* names = nullptr;
  if (natsConnection_JetStream(&js, nc, nullptr) == NATS_OK && js_StreamNames(&names, js, nullptr, nullptr) == NATS_OK) {
    for (int i = 0; i < names->Count && leader < 0; ++i) {
      if (std::string_view(names->List[i]).substr(0, prefix.size()) != prefix) continue;
      jsStreamInfo* info = nullptr;
      if (js_GetStreamInfo(&info, js, names->List[i], nullptr, nullptr) == NATS_OK) {
        if (info->Cluster != nullptr && info->Cluster->Leader != nullptr && info->Cluster->Leader[0] == 'n') {
          leader = std::atoi(info->Cluster->Leader + 1);
        }
        jsStreamInfo_Destroy(info);
      }
    }
    jsStreamNamesList_Destroy(names);
  }
  jsCtx_Destroy(js);
  natsConnection_Destroy(nc);
  return leader;
}

// The guarantee of a 3-server cluster with 3 replicas: no acknowledged frame is lost when any
// one server dies. Frames are acknowledged before and after one server is killed (-9); appends
// refused during the fail-over are sent again, as a robot does; every acknowledged frame is then
// replayed exactly once, in order, from the two servers left, and the map store's blocks too.
TEST(JetStreamClusterTest, NoAcknowledgedFrameIsLostWhenOneOfThreeServersDies) {
  testdata::TempDir dir;
  auto cluster = testdata::NatsServer::StartCluster(dir.File("cluster"), 3);
  ASSERT_TRUE(cluster.ok()) << cluster.status().ToString();
  JetStreamOptions options = ThreeReplicaOptions(*cluster);
  auto log = JetStreamScanLog::Connect(options);
  ASSERT_TRUE(log.ok()) << log.status().ToString();
  auto store = JetStreamMapStore::Connect(options);
  ASSERT_TRUE(store.ok()) << store.status().ToString();
  // Sends seq until it is acknowledged (the cluster elects its leaders at start and after the
  // kill); false after 30 s.
  const auto ack = [&](uint64_t seq) {
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(30);
    while (std::chrono::steady_clock::now() < deadline) {
      auto r = AppendAndWait(**log, "m", {"car", seq}, "frame " + std::to_string(seq));
      if (r.ok()) return true;
      std::this_thread::sleep_for(std::chrono::milliseconds(200));
    }
    return false;
  };
  for (uint64_t seq = 1; seq <= 20; ++seq) ASSERT_TRUE(ack(seq)) << seq;
  Status created = (*store)->CreateMap({"m", "M", ""});
  for (int i = 0; i < 100 && !created.ok(); ++i) {
    std::this_thread::sleep_for(std::chrono::milliseconds(200));
    created = (*store)->CreateMap({"m", "M", ""});
    if (created.code() == StatusCode::kAlreadyExists) created = Status::Ok();
  }
  ASSERT_TRUE(created.ok()) << created.ToString();
  // A new replicated bucket elects its leader first: the runtime's flush is retried like this.
  Status flushed = UnavailableError("not tried");
  for (int i = 0; i < 150 && !flushed.ok(); ++i) {
    flushed = (*store)->PutBatch("m", std::vector<BlockWrite>{BlockWrite{{0, 0, 0}, std::nullopt, 1, 20, "block"}}, {1, 1, 20});
    if (!flushed.ok()) std::this_thread::sleep_for(std::chrono::milliseconds(200));
  }
  ASSERT_TRUE(flushed.ok()) << flushed.ToString();

  // Kill the server leading the scan log's stream: its fail-over is what a crash costs.
  const int leader = StreamLeaderIndex(options.url, "MAPLOG_");
  ASSERT_GE(leader, 0) << "no leader of the scan log's stream";
  (*cluster)[static_cast<size_t>(leader)]->Kill();
  const auto killed = std::chrono::steady_clock::now();
  ASSERT_TRUE(ack(21));
  const double failover_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - killed).count();
  RecordProperty("first_ack_after_leader_kill_s", std::to_string(failover_s));
  std::printf("first frame acknowledged %.2f s after the stream leader n%d was killed\n", failover_s, leader);
  for (uint64_t seq = 22; seq <= 40; ++seq) ASSERT_TRUE(ack(seq)) << seq;

  std::vector<std::string> replayed = ReplayText(**log, "m");
  ASSERT_EQ(replayed.size(), 40u);
  for (uint64_t seq = 1; seq <= 40; ++seq) {
    EXPECT_EQ(replayed[seq - 1], std::to_string(seq) + ":car#" + std::to_string(seq) + "=frame " + std::to_string(seq));
  }
  EXPECT_EQ((*log)->LastFor("m", "car")->value(), 40u);
  // Reads go to each bucket's stream leader: where the killed server led a bucket, its reads
  // are UNAVAILABLE until the bucket elected another (a reader tries again), and then find what
  // was stored.
  StatusOr<std::optional<StoredBlock>> block = UnavailableError("not read");
  StatusOr<MapCounters> counters = UnavailableError("not read");
  const auto read_deadline = std::chrono::steady_clock::now() + std::chrono::seconds(30);
  while ((!block.ok() || !counters.ok()) && std::chrono::steady_clock::now() < read_deadline) {
    block = (*store)->Get("m", {0, 0, 0});
    counters = (*store)->GetCounters("m");
    if (!block.ok() || !counters.ok()) std::this_thread::sleep_for(std::chrono::milliseconds(200));
  }
  ASSERT_TRUE(block.ok()) << block.status().ToString();
  ASSERT_TRUE(block->has_value()) << "the block stored before the kill";
  EXPECT_EQ((*block)->bytes, "block");
  ASSERT_TRUE(counters.ok()) << counters.status().ToString();
  EXPECT_EQ(*counters, (MapCounters{1, 1, 20}));
}

// A small tmpfs at a folder for a test's life: one server's disk that can fill up. Mounting needs
// root (CAP_SYS_ADMIN); Mount says whether it could.
class SmallDisk {
 public:
  bool Mount(const std::string& path, int megabytes) {
    std::filesystem::create_directories(path);
    const std::string size = "size=" + std::to_string(megabytes) + "m";
    if (::mount("tmpfs", path.c_str(), "tmpfs", 0, size.c_str()) != 0) return false;
    path_ = path;
    return true;
  }
  uint64_t FreeBytes() const {
    struct statvfs fs {};
    return ::statvfs(path_.c_str(), &fs) == 0 ? static_cast<uint64_t>(fs.f_bavail) * fs.f_frsize : 0;
  }
  uint64_t UsedBytes() const {
    struct statvfs fs {};
    return ::statvfs(path_.c_str(), &fs) == 0 ? static_cast<uint64_t>(fs.f_blocks - fs.f_bfree) * fs.f_frsize : 0;
  }
  // Fills it up to `leave_bytes` free with one file; Free removes it.
  void Fill(uint64_t leave_bytes) {
    const uint64_t free = FreeBytes();
    std::ofstream filler(path_ + "/filler", std::ios::binary);
    const std::string chunk(64 * 1024, 'x');
    for (uint64_t written = 0; written + leave_bytes + chunk.size() <= free; written += chunk.size()) filler << chunk;
  }
  void Free() { std::filesystem::remove(path_ + "/filler"); }
  ~SmallDisk() {
    if (!path_.empty()) ::umount2(path_.c_str(), MNT_DETACH);
  }

 private:
  std::string path_;
};

// One server of three runs out of disk while a robot streams. Where that server only follows, the
// two others store and acknowledge every frame; where it leads the stream (or the cluster's
// metadata) nats-server 2.9 stalls the stream, and the robot's frame stays unacknowledged, sent
// again, until the space returns and the server is restarted. Either way no frame is acknowledged
// that the log does not hold, and afterwards the robot's frames are acknowledged again and the
// server holds the whole stream.
TEST(JetStreamClusterTest, AFullDiskOnOneServerGivesNoAckThatIsNotStoredAndRecoversWhenSpaceReturns) {
  testdata::TempDir dir;
  SmallDisk disk;  // before the cluster: unmounted after its servers stopped
  if (!disk.Mount(dir.File("cluster") + "/n2", 48)) {
    GTEST_SKIP() << "a small tmpfs for one server's disk needs root: " << std::strerror(errno);
  }
  auto cluster = testdata::NatsServer::StartCluster(dir.File("cluster"), 3);
  ASSERT_TRUE(cluster.ok()) << cluster.status().ToString();
  JetStreamOptions options = ThreeReplicaOptions(*cluster);
  options.max_log_bytes = int64_t{16} << 20;  // within what the small disk can reserve
  auto log = JetStreamScanLog::Connect(options);
  ASSERT_TRUE(log.ok()) << log.status().ToString();
  const std::string payload(100 * 1024, 'p');
  const auto frame = [&](uint64_t seq) { return std::to_string(seq) + payload; };
  std::vector<uint64_t> acked;
  size_t refusals = 0;
  using Clock = std::chrono::steady_clock;
  // Sends seq until it is acknowledged, as a robot does; false when `until` came first.
  const auto ack = [&](uint64_t seq, Clock::time_point until) {
    while (Clock::now() < until) {
      auto r = AppendAndWait(**log, "m", {"car", seq}, frame(seq));
      if (r.ok()) {
        acked.push_back(seq);
        return true;
      }
      ++refusals;
      std::this_thread::sleep_for(std::chrono::milliseconds(200));
    }
    return false;
  };
  const auto in = [](int seconds) { return Clock::now() + std::chrono::seconds(seconds); };
  for (uint64_t seq = 1; seq <= 5; ++seq) ASSERT_TRUE(ack(seq, in(30))) << seq;

  // n2's disk fills: 1 MB left for 40 frames of 100 kB, 20 s to send them.
  disk.Fill(1 << 20);
  ASSERT_LT(disk.FreeBytes(), uint64_t{2} << 20);
  const auto full_until = in(20);
  uint64_t next = 6;
  while (next <= 45 && ack(next, full_until)) ++next;
  const size_t acked_while_full = acked.size() - 5;

  // Space returns; n2 is restarted (nats-server 2.9 turns JetStream off on a server out of
  // space) and catches up; the robot sends on from its first unacknowledged frame.
  disk.Free();
  (*cluster)[2]->Kill();
  ASSERT_TRUE((*cluster)[2]->Restart().ok());
  const auto restarted = Clock::now();
  for (; next <= 55; ++next) ASSERT_TRUE(ack(next, in(30))) << next << " after n2's disk had space again";
  const double first_ack_s = std::chrono::duration<double>(Clock::now() - restarted).count();

  // Every acknowledged frame, and only those, once each, in order, with its bytes.
  std::vector<uint64_t> seqs;
  size_t wrong = 0;
  const Status replayed = (*log)->Replay("m", 0, [&](const LogRecord& r) {
    seqs.push_back(r.frame.seq);
    wrong += std::string(r.bytes) == frame(r.frame.seq) ? 0 : 1;
    return true;
  });
  ASSERT_TRUE(replayed.ok()) << replayed.ToString();
  std::vector<uint64_t> all(55);
  for (uint64_t seq = 1; seq <= 55; ++seq) all[seq - 1] = seq;
  EXPECT_EQ(acked, all);
  EXPECT_EQ(seqs, acked);
  EXPECT_EQ(wrong, 0u);
  // n2 holds the stream again.
  const auto deadline = in(30);
  while (disk.UsedBytes() < 55 * payload.size() && Clock::now() < deadline) {
    std::this_thread::sleep_for(std::chrono::milliseconds(200));
  }
  EXPECT_GE(disk.UsedBytes(), 55 * payload.size()) << "n2 caught up on the stream";
  std::printf("with n2's disk full: %zu of 40 frames acknowledged in 20 s; after its restart all 55 within %.1f s; "
              "%zu appends refused and sent again\n",
              acked_while_full, first_ack_s, refusals);
  RecordProperty("frames_acked_while_full", std::to_string(acked_while_full));
}

// An experiment, not a CI test (disabled; run with --gtest_also_run_disabled_tests): does
// nats-server keep every acknowledged write of a 3-replica KV bucket when its servers are
// killed with -9 one at a time and started again, as the cluster fault test does? Each round
// writes new keys and rewrites others (each acknowledged), kills one server while writing,
// restarts it; at the end every key's last acknowledged value is read from the stream's leader.
TEST(JetStreamClusterTest, DISABLED_AcknowledgedKvWritesSurviveServersKilledOneAtATime) {
  testdata::TempDir dir;
  auto cluster = testdata::NatsServer::StartCluster(dir.File("cluster"), 3);
  ASSERT_TRUE(cluster.ok()) << cluster.status().ToString();
  JetStreamOptions options = ThreeReplicaOptions(*cluster);
  auto connection = jetstream::Connection::Open(options);
  ASSERT_TRUE(connection.ok()) << connection.status().ToString();
  StatusOr<kvStore*> kv = UnavailableError("not opened");
  for (int i = 0; i < 50 && !kv.ok(); ++i) {
    kv = (*connection)->OpenBucket("EXPERIMENT", "kill -9 experiment");
    if (!kv.ok()) std::this_thread::sleep_for(std::chrono::milliseconds(200));
  }
  ASSERT_TRUE(kv.ok()) << kv.status().ToString();
  std::map<std::string, std::string> acked;
  size_t refused = 0;
  const std::string payload(2000, 'v');
  for (int round = 0; round < 10; ++round) {
    std::atomic<bool> writing{true};
    std::thread writer([&] {
      for (int i = 0; writing || i < 200; ++i) {
        // Half new keys, half rewrites of 50 keys (as the map counters and blocks are).
        const std::string key = i % 2 == 0 ? "r" + std::to_string(round) + "k" + std::to_string(i)
                                           : "again" + std::to_string(i % 100);
        const std::string value = key + "@" + std::to_string(round) + "." + std::to_string(i) + payload;
        uint64_t revision = 0;
        if (kvStore_Put(&revision, *kv, key.c_str(), value.data(), static_cast<int>(value.size())) == NATS_OK) {
          acked[key] = value;  // the last acknowledged value of the key
        } else {
          ++refused;
          std::this_thread::sleep_for(std::chrono::milliseconds(20));
        }
        if (i > 5000) break;
      }
    });
    std::this_thread::sleep_for(std::chrono::milliseconds(300));
    const size_t victim = static_cast<size_t>(round) % cluster->size();
    (*cluster)[victim]->Kill();
    std::this_thread::sleep_for(std::chrono::milliseconds(500));
    ASSERT_TRUE((*cluster)[victim]->Restart().ok());
    std::this_thread::sleep_for(std::chrono::milliseconds(1500));
    writing = false;
    writer.join();
  }
  std::this_thread::sleep_for(std::chrono::seconds(3));
  size_t missing = 0, unreadable = 0;
  std::string first_missing;
  for (const auto& [key, value] : acked) {
    StatusOr<std::optional<jetstream::KvValue>> got = UnavailableError("not read");
    for (int i = 0; i < 20 && !got.ok(); ++i) {
      got = (*connection)->KvGet(*kv, key);
      if (!got.ok()) std::this_thread::sleep_for(std::chrono::milliseconds(200));
    }
    if (!got.ok()) {
      ++unreadable;
    } else if (!got->has_value() || (*got)->bytes != value) {
      if (missing++ == 0) first_missing = key;
    }
  }
  std::printf("%zu keys written and acknowledged (%zu puts refused) over 10 kills; %zu missing or other (first %s), "
              "%zu unreadable\n",
              acked.size(), refused, missing, first_missing.c_str(), unreadable);
  kvStore_Destroy(*kv);
  EXPECT_EQ(missing, 0u);
  EXPECT_EQ(unreadable, 0u);
}

TEST(JetStreamScanLogTest, AnUnreachableServerIsUnavailableNamingTheUrl) {
  JetStreamOptions options;
  options.url = "nats://127.0.0.1:1";  // nothing listens on port 1
  options.request_timeout_s = 1;
  auto log = JetStreamScanLog::Connect(options);
  ASSERT_FALSE(log.ok());
  EXPECT_EQ(log.status().code(), StatusCode::kUnavailable);
  EXPECT_NE(log.status().message().find("nats://127.0.0.1:1"), std::string::npos) << log.status().message();
}

}  // namespace
}  // namespace mapserver::storage
