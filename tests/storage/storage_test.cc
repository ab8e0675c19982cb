// ScanLog, MapStore and RobotStore semantics, one typed suite run against the in-memory and the RocksDB
// implementations (real RocksDB in a temporary folder), the ScanLog's also against JetStream (a real
// nats-server), plus RocksDB's durability across reopen.
#include <gtest/gtest.h>

// GCC 12 reports a false -Wrestrict inside std::operator+(const char*, std::string&&) when
// inlined (GCC bug 105329); these tests build many such messages.
#pragma GCC diagnostic ignored "-Wrestrict"

#include <atomic>
#include <map>
#include <mutex>
#include <random>
#include <set>
#include <thread>
#include <type_traits>

#include "storage/jetstream_map_store.h"
#include "storage/jetstream_scan_log.h"
#include "storage/keys.h"
#include "storage/memory_storage.h"
#include "storage/rocksdb_storage.h"
#include "tests/testdata/nats_server.h"
#include "tests/testdata/testdata.h"

namespace mapserver::storage {
namespace {

struct MemoryBackend {
  InMemoryScanLog log_impl;
  InMemoryMapStore store_impl;
  InMemoryRobotStore robots_impl;
  ScanLog& log() { return log_impl; }
  MapStore& store() { return store_impl; }
  RobotStore& robots() { return robots_impl; }
};

struct RocksBackend {
  testdata::TempDir dir;
  std::unique_ptr<RocksDbStorage> db;
  RocksBackend() {
    auto opened = RocksDbStorage::Open(dir.File("db"));
    EXPECT_TRUE(opened.ok()) << opened.status().ToString();
    if (opened.ok()) db = std::move(*opened);
  }
  ScanLog& log() { return db->scan_log(); }
  MapStore& store() { return db->map_store(); }
  RobotStore& robots() { return db->robot_store(); }
};

struct JetStreamBackend;  // below

template <typename Backend>
class StorageTest : public ::testing::Test {
 protected:
  void SetUp() override {
    if constexpr (std::is_same_v<Backend, JetStreamBackend>) {
      ASSERT_NE(backend_.jetstream, nullptr) << "no JetStream server (deploy/install-deps.sh installs nats-server)";
    }
  }
  ScanLog& log() { return backend_.log(); }
  MapStore& store() { return backend_.store(); }
  RobotStore& robots() { return backend_.robots(); }

  void CreateMap(const std::string& id) { ASSERT_TRUE(store().CreateMap({id, "name of " + id, "meta"}).ok()); }
  static BlockWrite Write(BlockPos p, uint64_t version, std::optional<uint64_t> expected = std::nullopt) {
    return BlockWrite{p, expected, version, version * 10, "block " + ToString(p) + " v" + std::to_string(version)};
  }

  Backend backend_;
};

// A real nats-server with JetStream on a free port and its own folder.
struct JetStreamBackend {
  testdata::TempDir dir;
  std::unique_ptr<testdata::NatsServer> server;
  std::unique_ptr<JetStreamScanLog> jetstream;
  std::unique_ptr<JetStreamMapStore> store_impl;
  std::unique_ptr<JetStreamRobotStore> robots_impl;
  JetStreamBackend() {
    auto started = testdata::NatsServer::Start(dir.File("nats"));
    EXPECT_TRUE(started.ok()) << started.status().ToString();
    if (!started.ok()) return;
    server = std::move(*started);
    JetStreamOptions options;
    options.url = server->url();
    auto log = JetStreamScanLog::Connect(options);
    auto store = JetStreamMapStore::Connect(options);
    auto robot_store = JetStreamRobotStore::Connect(options);
    EXPECT_TRUE(log.ok()) << log.status().ToString();
    EXPECT_TRUE(store.ok()) << store.status().ToString();
    EXPECT_TRUE(robot_store.ok()) << robot_store.status().ToString();
    if (!log.ok() || !store.ok() || !robot_store.ok()) return;
    jetstream = std::move(*log);
    store_impl = std::move(*store);
    robots_impl = std::move(*robot_store);
  }
  ScanLog& log() { return *jetstream; }
  MapStore& store() { return *store_impl; }
  RobotStore& robots() { return *robots_impl; }
};

using Backends = ::testing::Types<MemoryBackend, RocksBackend, JetStreamBackend>;
TYPED_TEST_SUITE(StorageTest, Backends);

// The scan log's semantics, the same for every implementation.
template <typename Backend>
class ScanLogTest : public ::testing::Test {
 protected:
  void SetUp() override {
    if constexpr (std::is_same_v<Backend, JetStreamBackend>) {
      ASSERT_NE(backend_.jetstream, nullptr) << "no JetStream server (deploy/install-deps.sh installs nats-server)";
    }
  }
  ScanLog& log() { return backend_.log(); }
  AppendResult MustAppend(std::string_view map, const std::string& robot, uint64_t seq, std::string bytes) {
    StatusOr<AppendResult> r = AppendAndWait(log(), map, {robot, seq}, std::move(bytes));
    EXPECT_TRUE(r.ok()) << r.status().ToString();
    return r.ok() ? *r : AppendResult{};
  }
  std::vector<std::pair<LogPosition, std::string>> ReplayAll(std::string_view map, LogPosition from = 0) {
    std::vector<std::pair<LogPosition, std::string>> out;
    const Status replayed = log().Replay(map, from, [&](const LogRecord& r) {
      out.emplace_back(r.position, r.frame.robot_id + "#" + std::to_string(r.frame.seq) + "=" + std::string(r.bytes));
      return true;
    });
    EXPECT_TRUE(replayed.ok()) << replayed.ToString();
    return out;
  }

  Backend backend_;
};

using LogBackends = ::testing::Types<MemoryBackend, RocksBackend, JetStreamBackend>;
TYPED_TEST_SUITE(ScanLogTest, LogBackends);

// ---------------------------------------------------------------------------------------------
// Scan log

TYPED_TEST(ScanLogTest, AppendsGetIncreasingPositionsAndReplayInOrder) {
  EXPECT_EQ(this->MustAppend("m", "r1", 1, "a").position, 1u);
  EXPECT_EQ(this->MustAppend("m", "r2", 7, "b").position, 2u);
  EXPECT_EQ(this->MustAppend("other", "r1", 1, "x").position, 1u);  // per map
  EXPECT_EQ(this->MustAppend("m", "r1", 2, "c").position, 3u);
  using V = std::vector<std::pair<LogPosition, std::string>>;
  EXPECT_EQ(this->ReplayAll("m"), (V{{1, "r1#1=a"}, {2, "r2#7=b"}, {3, "r1#2=c"}}));
  EXPECT_EQ(this->ReplayAll("m", 2), (V{{2, "r2#7=b"}, {3, "r1#2=c"}}));
  EXPECT_EQ(this->ReplayAll("other"), (V{{1, "r1#1=x"}}));
  EXPECT_TRUE(this->ReplayAll("unknown").empty());
  EXPECT_EQ(*this->log().LastPosition("m"), 3u);
  size_t seen = 0;  // a visitor can stop the replay
  ASSERT_TRUE(this->log().Replay("m", 0, [&](const LogRecord&) { return ++seen < 2; }).ok());
  EXPECT_EQ(seen, 2u);
}

// Stats: the last position everywhere; where the engine tells the bytes (JetStream), they grow
// with the frames and shrink when they are released.
TYPED_TEST(ScanLogTest, StatsTellTheLastPositionAndTheBytesWhereKnown) {
  auto empty = this->log().Stats("m");
  ASSERT_TRUE(empty.ok()) << empty.status().ToString();
  EXPECT_EQ(empty->last_position, 0u);
  this->MustAppend("m", "r1", 1, std::string(1000, 'a'));
  this->MustAppend("m", "r1", 2, std::string(1000, 'b'));
  auto two = this->log().Stats("m");
  ASSERT_TRUE(two.ok()) << two.status().ToString();
  EXPECT_EQ(two->last_position, 2u);
  ASSERT_TRUE(this->log().Release("m", 1).ok());
  auto released = this->log().Stats("m");
  ASSERT_TRUE(released.ok()) << released.status().ToString();
  EXPECT_EQ(released->last_position, 2u);  // positions are never reused
  EXPECT_EQ(released->stored_bytes.has_value(), two->stored_bytes.has_value());
  EXPECT_EQ(two->stored_bytes.has_value(), this->log().SharedByNodes());  // JetStream tells them
  if (two->stored_bytes) {
    EXPECT_GE(*two->stored_bytes, 2000u);
    EXPECT_LT(*released->stored_bytes, *two->stored_bytes);
    EXPECT_GE(*released->stored_bytes, 1000u);
  }
}

TYPED_TEST(ScanLogTest, DuplicateAppendStoresOnceAndReturnsTheOriginalPosition) {
  EXPECT_EQ(this->MustAppend("m", "r1", 1, "a").position, 1u);
  EXPECT_EQ(this->MustAppend("m", "r1", 2, "b").position, 2u);
  const AppendResult again = this->MustAppend("m", "r1", 1, "a (resent)");
  EXPECT_TRUE(again.duplicate);
  EXPECT_EQ(again.position, 1u);
  EXPECT_TRUE(this->MustAppend("m", "r1", 2, "b").duplicate);
  EXPECT_FALSE(this->MustAppend("m", "r2", 1, "other robot, same seq").duplicate);
  EXPECT_EQ(this->ReplayAll("m").size(), 3u);
  EXPECT_EQ(*this->log().LastPosition("m"), 3u);
}

TYPED_TEST(ScanLogTest, ConcurrentDuplicatesInOneGroupAreStoredOnce) {
  std::atomic<int> done{0}, duplicates{0};
  std::mutex m;
  std::set<LogPosition> positions;
  for (int i = 0; i < 20; ++i) {
    this->log().Append("m", {"r", 5}, "same frame", [&](StatusOr<AppendResult> r) {
      ASSERT_TRUE(r.ok()) << r.status().ToString();
      duplicates += r->duplicate;
      std::lock_guard lock(m);
      positions.insert(r->position);
      ++done;
    });
  }
  while (done.load() < 20) std::this_thread::yield();
  EXPECT_EQ(duplicates.load(), 19);
  EXPECT_EQ(positions, (std::set<LogPosition>{1}));
  EXPECT_EQ(this->ReplayAll("m").size(), 1u);
}

TYPED_TEST(ScanLogTest, LastForTracksEachRobotAndSurvivesRelease) {
  EXPECT_FALSE(this->log().LastFor("m", "r1")->has_value());
  this->MustAppend("m", "r1", 3, "a");
  this->MustAppend("m", "r2", 10, "b");
  this->MustAppend("m", "r1", 4, "c");
  EXPECT_EQ(this->log().LastFor("m", "r1")->value(), 4u);
  EXPECT_EQ(this->log().LastFor("m", "r2")->value(), 10u);
  ASSERT_TRUE(this->log().Release("m", 3).ok());
  EXPECT_TRUE(this->ReplayAll("m").empty());
  EXPECT_EQ(this->log().LastFor("m", "r1")->value(), 4u);
  // A resend of a released frame is still a duplicate (its position is gone: 0).
  const AppendResult resent = this->MustAppend("m", "r1", 3, "a");
  EXPECT_TRUE(resent.duplicate);
  EXPECT_EQ(resent.position, 0u);
}

// A seq the robot skipped and sends late was never stored: it is refused, never acknowledged as
// durable (the probe's case: up to N, then N+10, then N+5) - before and after a release, and for
// a first seq above 1.
TYPED_TEST(ScanLogTest, ASkippedSeqSentLateIsRefusedNotAcknowledged) {
  for (uint64_t s = 1; s <= 5; ++s) this->MustAppend("m", "r", s, std::to_string(s));
  this->MustAppend("m", "r", 15, "15");
  this->MustAppend("late-start", "r", 7, "7");
  for (int round = 0; round < 2; ++round) {
    SCOPED_TRACE(round);
    const StatusOr<AppendResult> skipped = AppendAndWait(this->log(), "m", {"r", 10}, "10");
    ASSERT_FALSE(skipped.ok());
    EXPECT_EQ(skipped.status().code(), StatusCode::kInvalidArgument);
    EXPECT_EQ(skipped.status().message().rfind("seq: 10 was skipped", 0), 0u) << skipped.status().message();
    for (uint64_t edge : {6u, 14u}) {
      EXPECT_FALSE(AppendAndWait(this->log(), "m", {"r", edge}, "x").ok()) << edge;
    }
    EXPECT_FALSE(AppendAndWait(this->log(), "late-start", {"r", 3}, "3").ok());
    // Frames it did send are duplicates, whether still held or released.
    EXPECT_TRUE(this->MustAppend("m", "r", 5, "5").duplicate);
    EXPECT_TRUE(this->MustAppend("m", "r", 15, "15").duplicate);
    ASSERT_TRUE(this->log().Release("m", 100).ok());
  }
  EXPECT_EQ(this->log().LastFor("m", "r")->value(), 15u);
  // Another robot's seqs are its own.
  EXPECT_FALSE(this->MustAppend("m", "other", 10, "10").duplicate);
}

TYPED_TEST(ScanLogTest, ReleaseTrimsUpToThePositionAndPositionsContinue) {
  for (uint64_t s = 1; s <= 5; ++s) this->MustAppend("m", "r", s, std::to_string(s));
  this->MustAppend("keep", "r", 1, "other map");
  ASSERT_TRUE(this->log().Release("m", 3).ok());
  const auto rest = this->ReplayAll("m");
  ASSERT_EQ(rest.size(), 2u);
  EXPECT_EQ(rest[0].first, 4u);
  EXPECT_EQ(rest[1].first, 5u);
  EXPECT_EQ(this->ReplayAll("keep").size(), 1u);
  EXPECT_EQ(this->MustAppend("m", "r", 6, "6").position, 6u);  // never reused
  ASSERT_TRUE(this->log().Release("m", 100).ok());
  EXPECT_TRUE(this->ReplayAll("m").empty());
  EXPECT_EQ(this->MustAppend("m", "r", 7, "7").position, 7u);
}

// Notes beside records (what a replay should not recompute): delivered with their records from
// any replay start, replaced by a second put, dropped by Release with their records, and never
// mixed between maps. An engine that keeps none delivers none and accepts the put.
TYPED_TEST(ScanLogTest, NotesComeBackWithTheirRecordsUntilReleased) {
  for (uint64_t s = 1; s <= 5; ++s) this->MustAppend("m", "r", s, std::to_string(s));
  this->MustAppend("other", "r", 1, "o");
  ASSERT_TRUE(this->log().PutNote("m", 2, "first").ok());
  ASSERT_TRUE(this->log().PutNote("m", 2, "second").ok());
  ASSERT_TRUE(this->log().PutNote("m", 4, std::string("a\0b", 3)).ok());
  ASSERT_TRUE(this->log().PutNote("other", 1, "of the other map").ok());
  EXPECT_EQ(this->log().PutNote("m", 0, "x").code(), StatusCode::kInvalidArgument);
  EXPECT_EQ(this->log().PutNote("", 1, "x").code(), StatusCode::kInvalidArgument);
  const auto notes_from = [&](std::string_view map, LogPosition from) {
    std::map<LogPosition, std::string> out;
    const Status replayed = this->log().Replay(map, from, [&](const LogRecord& r) {
      if (!r.note.empty()) out[r.position] = std::string(r.note);
      return true;
    });
    EXPECT_TRUE(replayed.ok()) << replayed.ToString();
    return out;
  };
  if (!this->log().KeepsNotes()) {
    EXPECT_TRUE(notes_from("m", 0).empty());
    return;
  }
  EXPECT_EQ(notes_from("m", 0), (std::map<LogPosition, std::string>{{2, "second"}, {4, std::string("a\0b", 3)}}));
  EXPECT_EQ(notes_from("m", 3), (std::map<LogPosition, std::string>{{4, std::string("a\0b", 3)}}));
  EXPECT_EQ(notes_from("other", 0), (std::map<LogPosition, std::string>{{1, "of the other map"}}));
  ASSERT_TRUE(this->log().Release("m", 2).ok());
  EXPECT_EQ(notes_from("m", 0), (std::map<LogPosition, std::string>{{4, std::string("a\0b", 3)}}));
  ASSERT_TRUE(this->log().Release("m", 4).ok());
  EXPECT_TRUE(notes_from("m", 0).empty());
  EXPECT_EQ(notes_from("other", 0).size(), 1u);
}

TYPED_TEST(ScanLogTest, BadFrameIdsAreRejectedNamingTheField) {
  StatusOr<AppendResult> r = AppendAndWait(this->log(), "", {"r", 1}, "x");
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().message().find("map_id"), std::string::npos);
  r = AppendAndWait(this->log(), "m", {"", 1}, "x");
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().message().find("robot_id"), std::string::npos);
  r = AppendAndWait(this->log(), "m", {"r", 0}, "x");
  ASSERT_FALSE(r.ok());
  EXPECT_NE(r.status().message().find("seq"), std::string::npos);
  EXPECT_TRUE(this->ReplayAll("m").empty());
}

TYPED_TEST(ScanLogTest, ConcurrentAppendsGetDensePositionsAndEachFrameOnce) {
  constexpr int kThreads = 8, kPerThread = 40;
  std::mutex m;
  std::set<LogPosition> positions;
  std::vector<std::thread> threads;
  for (int t = 0; t < kThreads; ++t) {
    threads.emplace_back([&, t] {
      for (uint64_t s = 1; s <= kPerThread; ++s) {
        StatusOr<AppendResult> r = AppendAndWait(this->log(), "m", {"robot" + std::to_string(t), s}, "frame");
        ASSERT_TRUE(r.ok()) << r.status().ToString();
        std::lock_guard lock(m);
        EXPECT_TRUE(positions.insert(r->position).second);
      }
    });
  }
  for (auto& t : threads) t.join();
  ASSERT_EQ(positions.size(), size_t{kThreads * kPerThread});
  EXPECT_EQ(*positions.begin(), 1u);
  EXPECT_EQ(*positions.rbegin(), LogPosition{kThreads * kPerThread});
  std::map<std::string, uint64_t> last_seq;  // each robot's frames replay in seq order
  for (const auto& [pos, text] : this->ReplayAll("m")) {
    const std::string robot = text.substr(0, text.find('#'));
    const uint64_t seq = std::stoull(text.substr(text.find('#') + 1));
    EXPECT_EQ(seq, last_seq[robot] + 1);
    last_seq[robot] = seq;
  }
}

// ---------------------------------------------------------------------------------------------
// Map store

TYPED_TEST(StorageTest, MapRecordsCreateGetListDelete) {
  MapStore& s = this->store();
  ASSERT_TRUE(s.CreateMap({"b", "Bravo", std::string("\0\x01", 2)}).ok());
  ASSERT_TRUE(s.CreateMap({"a", "Alpha", ""}).ok());
  EXPECT_EQ(s.CreateMap({"a", "again", ""}).code(), StatusCode::kAlreadyExists);
  EXPECT_EQ(s.CreateMap({"", "x", ""}).code(), StatusCode::kInvalidArgument);
  StatusOr<MapRecord> b = s.GetMap("b");
  ASSERT_TRUE(b.ok());
  EXPECT_EQ(*b, (MapRecord{"b", "Bravo", std::string("\0\x01", 2)}));
  EXPECT_EQ(s.GetMap("zzz").status().code(), StatusCode::kNotFound);
  StatusOr<std::vector<MapRecord>> all = s.ListMaps();
  ASSERT_TRUE(all.ok());
  ASSERT_EQ(all->size(), 2u);
  EXPECT_EQ((*all)[0].id, "a");
  EXPECT_EQ(*s.GetCounters("a"), MapCounters{});
  ASSERT_TRUE(s.Put("a", this->Write({1, 2, 3}, 1)).ok());
  ASSERT_TRUE(s.DeleteMap("a").ok());
  EXPECT_EQ(s.DeleteMap("a").code(), StatusCode::kNotFound);
  EXPECT_EQ(s.Get("a", {1, 2, 3}).status().code(), StatusCode::kNotFound);
  this->CreateMap("a");  // recreated: empty
  EXPECT_FALSE(s.Get("a", {1, 2, 3})->has_value());
}

TYPED_TEST(StorageTest, BlockCallsOnAnUnknownMapAreNotFound) {
  MapStore& s = this->store();
  EXPECT_EQ(s.Get("nope", {0, 0, 0}).status().code(), StatusCode::kNotFound);
  EXPECT_EQ(s.Put("nope", this->Write({0, 0, 0}, 1)).code(), StatusCode::kNotFound);
  EXPECT_EQ(s.PutBatch("nope", {}, {}).code(), StatusCode::kNotFound);
  EXPECT_EQ(s.Changes("nope", 0, [](const StoredBlock&) { return true; }).code(), StatusCode::kNotFound);
}

TYPED_TEST(StorageTest, PutIsCompareAndSetOnTheStoredVersion) {
  this->CreateMap("m");
  MapStore& s = this->store();
  ASSERT_TRUE(s.Put("m", this->Write({1, -2, 3}, 5, 0)).ok());  // expected absent
  Status conflict = s.Put("m", this->Write({1, -2, 3}, 6, 0));    // someone else wrote it
  EXPECT_EQ(conflict.code(), StatusCode::kAborted);
  EXPECT_NE(conflict.message().find("expected version 0, stored 5"), std::string::npos) << conflict.message();
  Status stale = s.Put("m", this->Write({1, -2, 3}, 4));  // a stale writer cannot roll back
  EXPECT_EQ(stale.code(), StatusCode::kFailedPrecondition);
  ASSERT_TRUE(s.Put("m", this->Write({1, -2, 3}, 5)).ok());  // an idempotent re-flush
  ASSERT_TRUE(s.Put("m", this->Write({1, -2, 3}, 9, 5)).ok());
  StatusOr<std::optional<StoredBlock>> b = s.Get("m", {1, -2, 3});
  ASSERT_TRUE(b.ok() && b->has_value());
  EXPECT_EQ((*b)->version, 9u);
  EXPECT_EQ((*b)->applied, 90u);
  EXPECT_EQ((*b)->pos, (BlockPos{1, -2, 3}));
  EXPECT_EQ((*b)->bytes, "block (1, -2, 3) v9");
  EXPECT_EQ(s.Put("m", this->Write({kBlockPosLimit, 0, 0}, 1)).code(), StatusCode::kInvalidArgument);
}

TYPED_TEST(StorageTest, PutBatchIsAllOrNothingWithTheCounters) {
  this->CreateMap("m");
  MapStore& s = this->store();
  ASSERT_TRUE(s.PutBatch("m", std::vector<BlockWrite>{this->Write({0, 0, 0}, 1, 0), this->Write({1, 0, 0}, 1, 0)},
                         {1, 1, 17}).ok());
  EXPECT_EQ(*s.GetCounters("m"), (MapCounters{1, 1, 17}));
  // The second write's CAS fails: the first one and the counters are not written either.
  Status s2 = s.PutBatch("m", std::vector<BlockWrite>{this->Write({0, 0, 0}, 2, 1), this->Write({1, 0, 0}, 2, 0)},
                         {2, 2, 30});
  EXPECT_EQ(s2.code(), StatusCode::kAborted);
  EXPECT_EQ((*s.Get("m", {0, 0, 0}))->version, 1u);
  EXPECT_EQ(*s.GetCounters("m"), (MapCounters{1, 1, 17}));
  EXPECT_EQ(s.PutBatch("m", std::vector<BlockWrite>{this->Write({5, 5, 5}, 3), this->Write({5, 5, 5}, 3)}, {3, 3, 40})
                .code(),
            StatusCode::kInvalidArgument);
  EXPECT_EQ(s.PutBatch("m", {}, {0, 0, 10}).code(), StatusCode::kFailedPrecondition);  // counters behind
  EXPECT_FALSE(s.Get("m", {5, 5, 5})->has_value());
}

// Robot checkpoints go with the counters of a PutBatch: the last one of a robot wins, other
// robots' stay, and deleting the map drops them.
TYPED_TEST(StorageTest, RobotCheckpointsAreStoredWithTheCountersAndDroppedWithTheMap) {
  this->CreateMap("m");
  this->CreateMap("mm");  // a map id that the other's prefix must not reach
  std::vector<RobotCheckpoint> first = {{"r1", "state 1 of r1"}, {"r2", std::string(3 << 20, 'x')}};
  ASSERT_TRUE(this->store().PutBatch("m", {}, {1, 1, 5}, first).ok());
  ASSERT_TRUE(this->store().PutBatch("mm", {}, {1, 1, 1}, std::vector<RobotCheckpoint>{{"r1", "other map"}}).ok());
  ASSERT_TRUE(this->store().PutBatch("m", {}, {2, 2, 9}, std::vector<RobotCheckpoint>{{"r1", "state 2 of r1"}}).ok());
  auto stored = this->store().Checkpoints("m");
  ASSERT_TRUE(stored.ok()) << stored.status().ToString();
  EXPECT_EQ(*stored, (std::vector<RobotCheckpoint>{{"r1", "state 2 of r1"}, first[1]}));
  // Written with the counters only: a batch refused for its counters changes no checkpoint.
  EXPECT_FALSE(this->store().PutBatch("m", {}, {1, 1, 1}, std::vector<RobotCheckpoint>{{"r1", "stale"}}).ok());
  EXPECT_EQ(this->store().Checkpoints("m")->at(0).bytes, "state 2 of r1");
  ASSERT_TRUE(this->store().DeleteMap("m").ok());
  this->CreateMap("m");
  EXPECT_TRUE(this->store().Checkpoints("m")->empty());
  EXPECT_EQ(this->store().Checkpoints("mm")->size(), 1u);
  EXPECT_EQ(this->store().Checkpoints("unknown").status().code(), StatusCode::kNotFound);
}

// ---------------------------------------------------------------------------------------------
// Robot store

// Records are keyed by (map, robot): a put replaces, List orders by map and then robot (each by
// its length-prefixed key, so "mm" does not sort between the robots of "m"), Delete removes one
// (an absent one is no error), and a batch with a bad id stores nothing.
TYPED_TEST(StorageTest, RobotRecordsArePutReplacedListedAndDeleted) {
  RobotStore& robots = this->robots();
  EXPECT_TRUE(robots.List()->empty());
  const std::vector<RobotRecord> first = {{"mm", "r1", "v1 of mm/r1"}, {"m", "r2", "v1 of m/r2"}, {"m", "r1", "v1 of m/r1"}};
  ASSERT_TRUE(robots.PutAll(first).ok());
  ASSERT_TRUE(robots.Put({"m", "r2", "v2 of m/r2"}).ok());
  auto listed = robots.List();
  ASSERT_TRUE(listed.ok()) << listed.status().ToString();
  EXPECT_EQ(*listed, (std::vector<RobotRecord>{{"m", "r1", "v1 of m/r1"}, {"m", "r2", "v2 of m/r2"}, {"mm", "r1", "v1 of mm/r1"}}));
  ASSERT_TRUE(robots.Delete("m", "r1").ok());
  ASSERT_TRUE(robots.Delete("m", "nobody").ok());
  EXPECT_EQ(*robots.List(), (std::vector<RobotRecord>{{"m", "r2", "v2 of m/r2"}, {"mm", "r1", "v1 of mm/r1"}}));
  const std::vector<RobotRecord> bad = {{"m", "r3", "fine"}, {"m", "", "no robot id"}};
  EXPECT_EQ(robots.PutAll(bad).code(), StatusCode::kInvalidArgument);
  EXPECT_EQ(robots.List()->size(), 2u) << "a refused batch stored a record";
  EXPECT_EQ(robots.Delete(std::string(256, 'm'), "r").code(), StatusCode::kInvalidArgument);
}

TYPED_TEST(StorageTest, MultiGetKeepsTheOrderAndReportsMissingBlocks) {
  this->CreateMap("m");
  ASSERT_TRUE(this->store().Put("m", this->Write({-1, -1, -1}, 2)).ok());
  ASSERT_TRUE(this->store().Put("m", this->Write({4, 0, 0}, 3)).ok());
  const std::vector<BlockPos> want = {{4, 0, 0}, {9, 9, 9}, {-1, -1, -1}};
  auto got = this->store().MultiGet("m", want);
  ASSERT_TRUE(got.ok()) << got.status().ToString();
  ASSERT_EQ(got->size(), 3u);
  EXPECT_EQ((*got)[0]->version, 3u);
  EXPECT_FALSE((*got)[1].has_value());
  EXPECT_EQ((*got)[2]->pos, (BlockPos{-1, -1, -1}));
}

TYPED_TEST(StorageTest, RegionScanReturnsExactlyTheBlocksInTheBox) {
  this->CreateMap("m");
  this->CreateMap("m2");  // a neighbour map's blocks never leak in
  std::mt19937 rng(4);
  std::uniform_int_distribution<int32_t> c(-12, 12);
  std::set<std::tuple<int32_t, int32_t, int32_t>> stored;
  std::vector<BlockWrite> writes;
  while (stored.size() < 600) {
    const BlockPos p{c(rng), c(rng), c(rng)};
    if (stored.emplace(p.x, p.y, p.z).second) writes.push_back(this->Write(p, 1));
  }
  ASSERT_TRUE(this->store().PutBatch("m", writes, {1, 1, 1}).ok());
  ASSERT_TRUE(this->store().PutBatch("m2", writes, {1, 1, 1}).ok());
  ASSERT_TRUE(this->store().Put("m2", this->Write({0, 0, 100}, 1)).ok());
  std::uniform_int_distribution<int32_t> e(0, 10);
  for (int trial = 0; trial < 60; ++trial) {
    BlockBox box;
    box.min = {c(rng), c(rng), c(rng)};
    box.max = {box.min.x + e(rng), box.min.y + e(rng), box.min.z + e(rng)};
    std::set<std::tuple<int32_t, int32_t, int32_t>> expected, got;
    for (const auto& t : stored) {
      if (box.Contains({std::get<0>(t), std::get<1>(t), std::get<2>(t)})) expected.insert(t);
    }
    uint64_t last_code = 0;
    bool ordered = true;
    ASSERT_TRUE(this->store().ScanRegion("m", box, [&](const StoredBlock& b) {
      ordered = ordered && (got.empty() || MortonOf(b.pos) > last_code);
      last_code = MortonOf(b.pos);
      EXPECT_EQ(b.bytes, "block " + ToString(b.pos) + " v1");
      got.emplace(b.pos.x, b.pos.y, b.pos.z);
      return true;
    }).ok());
    EXPECT_EQ(got, expected) << "box " << ToString(box.min) << " .. " << ToString(box.max);
    EXPECT_TRUE(ordered);
  }
  EXPECT_EQ(this->store().ScanRegion("m", {{1, 0, 0}, {0, 0, 0}}, [](const StoredBlock&) { return true; }).code(),
            StatusCode::kInvalidArgument);
}

TYPED_TEST(StorageTest, ChangesListBlocksNewerThanAVersionInVersionOrder) {
  this->CreateMap("m");
  MapStore& s = this->store();
  ASSERT_TRUE(s.Put("m", this->Write({0, 0, 0}, 3)).ok());
  ASSERT_TRUE(s.Put("m", this->Write({1, 0, 0}, 1)).ok());
  ASSERT_TRUE(s.Put("m", this->Write({2, 0, 0}, 2)).ok());
  ASSERT_TRUE(s.Put("m", this->Write({1, 0, 0}, 4)).ok());  // moves to the end of the stream
  auto versions_since = [&](uint64_t since) {
    std::vector<std::pair<int32_t, uint64_t>> out;
    EXPECT_TRUE(s.Changes("m", since, [&](const StoredBlock& b) {
      out.emplace_back(b.pos.x, b.version);
      return true;
    }).ok());
    return out;
  };
  using V = std::vector<std::pair<int32_t, uint64_t>>;
  EXPECT_EQ(versions_since(0), (V{{2, 2}, {0, 3}, {1, 4}}));
  EXPECT_EQ(versions_since(2), (V{{0, 3}, {1, 4}}));
  EXPECT_TRUE(versions_since(4).empty());
  EXPECT_TRUE(versions_since(UINT64_MAX).empty());
}

// ---------------------------------------------------------------------------------------------
// RocksDB only: durability and the group commit.

TEST(RocksDbStorageTest, EverythingIsThereAfterReopen) {
  testdata::TempDir dir;
  {
    auto db = RocksDbStorage::Open(dir.File("db"));
    ASSERT_TRUE(db.ok()) << db.status().ToString();
    for (uint64_t s = 1; s <= 3; ++s) ASSERT_TRUE(AppendAndWait((*db)->scan_log(), "m", {"r", s}, "f" + std::to_string(s)).ok());
    ASSERT_TRUE((*db)->scan_log().Release("m", 1).ok());
    ASSERT_TRUE((*db)->map_store().CreateMap({"m", "M", "cfg"}).ok());
    ASSERT_TRUE((*db)->map_store().PutBatch("m", std::vector<BlockWrite>{{{3, 2, 1}, 0, 7, 2, "bytes"}}, {7, 7, 2}).ok());
    ASSERT_TRUE((*db)->robot_store().PutAll(std::vector<RobotRecord>{{"m", "r", "robot r"}, {"m", "gone", "x"}}).ok());
    ASSERT_TRUE((*db)->robot_store().Delete("m", "gone").ok());
  }
  auto db = RocksDbStorage::Open(dir.File("db"));
  ASSERT_TRUE(db.ok()) << db.status().ToString();
  ScanLog& log = (*db)->scan_log();
  std::vector<LogPosition> positions;
  ASSERT_TRUE(log.Replay("m", 0, [&](const LogRecord& r) {
    positions.push_back(r.position);
    EXPECT_EQ(r.bytes, "f" + std::to_string(r.frame.seq));
    return true;
  }).ok());
  EXPECT_EQ(positions, (std::vector<LogPosition>{2, 3}));
  EXPECT_EQ(log.LastFor("m", "r")->value(), 3u);
  EXPECT_TRUE(AppendAndWait(log, "m", {"r", 3}, "again")->duplicate);
  EXPECT_EQ(AppendAndWait(log, "m", {"r", 4}, "f4")->position, 4u);
  EXPECT_EQ((*db)->map_store().GetMap("m")->metadata, "cfg");
  EXPECT_EQ(*(*db)->map_store().GetCounters("m"), (MapCounters{7, 7, 2}));
  auto b = (*db)->map_store().Get("m", {3, 2, 1});
  ASSERT_TRUE(b.ok() && b->has_value());
  EXPECT_EQ((*b)->bytes, "bytes");
  EXPECT_EQ((*b)->version, 7u);
  EXPECT_EQ(*(*db)->robot_store().List(), (std::vector<RobotRecord>{{"m", "r", "robot r"}}));
}

// A flush larger than RocksDB's write chunks (~4 MB): a CAS failure in the last chunk still writes
// nothing; a good batch is whole after reopening; CAS after reopen sees the stored versions.
TEST(RocksDbStorageTest, LargeBatchesAreWrittenInChunksAndCheckedFirst) {
  testdata::TempDir dir;
  constexpr int kBlocks = 40;  // 40 x 300 kB = 12 MB
  const auto bytes_of = [](int i, uint64_t v) { return std::string(300000, static_cast<char>('a' + i % 26)) + std::to_string(v); };
  {
    auto db = RocksDbStorage::Open(dir.File("db"));
    ASSERT_TRUE(db.ok()) << db.status().ToString();
    MapStore& s = (*db)->map_store();
    ASSERT_TRUE(s.CreateMap({"m", "M", ""}).ok());
    std::vector<BlockWrite> first;
    for (int i = 0; i < kBlocks; ++i) first.push_back({{i, 0, 0}, 0, 1, 5, bytes_of(i, 1)});
    ASSERT_TRUE(s.PutBatch("m", first, {1, 1, 5}).ok());
    std::vector<BlockWrite> bad;
    for (int i = 0; i < kBlocks; ++i) bad.push_back({{i, 0, 0}, uint64_t{1}, 2, 9, bytes_of(i, 2)});
    bad.back().expected_version = 7;  // the last block's CAS fails
    EXPECT_EQ(s.PutBatch("m", bad, {2, 2, 9}).code(), StatusCode::kAborted);
    for (int i = 0; i < kBlocks; ++i) EXPECT_EQ((*s.Get("m", {i, 0, 0}))->version, 1u) << i;
    EXPECT_EQ(*s.GetCounters("m"), (MapCounters{1, 1, 5}));
    bad.back().expected_version = 1;
    ASSERT_TRUE(s.PutBatch("m", bad, {2, 2, 9}).ok());
  }
  auto db = RocksDbStorage::Open(dir.File("db"));
  ASSERT_TRUE(db.ok()) << db.status().ToString();
  MapStore& s = (*db)->map_store();
  EXPECT_EQ(*s.GetCounters("m"), (MapCounters{2, 2, 9}));
  for (int i = 0; i < kBlocks; ++i) {
    auto b = s.Get("m", {i, 0, 0});
    ASSERT_TRUE(b.ok() && b->has_value()) << i;
    EXPECT_EQ((*b)->version, 2u);
    EXPECT_EQ((*b)->bytes, bytes_of(i, 2));
  }
  size_t changed = 0;
  ASSERT_TRUE(s.Changes("m", 1, [&](const StoredBlock& b) { changed += b.version == 2; return true; }).ok());
  EXPECT_EQ(changed, static_cast<size_t>(kBlocks));
  EXPECT_EQ(s.Put("m", {{3, 0, 0}, uint64_t{1}, 3, 10, "x"}).code(), StatusCode::kAborted);  // stored is 2
  EXPECT_TRUE(s.Put("m", {{3, 0, 0}, uint64_t{2}, 3, 10, "x"}).ok());
  EXPECT_EQ(s.Put("m", {{3, 0, 0}, uint64_t{2}, 4, 11, "y"}).code(), StatusCode::kAborted);   // now 3
}

TEST(RocksDbStorageTest, SecondOpenOfTheSameFolderFailsNamingIt) {
  testdata::TempDir dir;
  auto first = RocksDbStorage::Open(dir.File("db"));
  ASSERT_TRUE(first.ok());
  auto second = RocksDbStorage::Open(dir.File("db"));
  ASSERT_FALSE(second.ok());
  EXPECT_NE(second.status().message().find(dir.File("db")), std::string::npos) << second.status().message();
}

TEST(RocksDbStorageTest, ConcurrentAppendsShareSyncedWrites) {
  testdata::TempDir dir;
  auto db = RocksDbStorage::Open(dir.File("db"));
  ASSERT_TRUE(db.ok());
  constexpr int kAppends = 400;
  std::atomic<int> done{0};
  for (int i = 0; i < kAppends; ++i) {
    (*db)->scan_log().Append("m", {"r" + std::to_string(i % 4), static_cast<uint64_t>(i / 4 + 1)}, std::string(1000, 'x'),
                             [&](StatusOr<AppendResult> r) {
                               EXPECT_TRUE(r.ok());
                               ++done;
                             });
  }
  while (done.load() < kAppends) std::this_thread::yield();
  EXPECT_EQ(*(*db)->scan_log().LastPosition("m"), LogPosition{kAppends});
  EXPECT_LT((*db)->log_writes(), uint64_t{kAppends / 4});
}

TEST(RocksDbStorageTest, AppendsQueuedAtCloseAreFinished) {
  testdata::TempDir dir;
  std::atomic<int> ok{0};
  {
    auto db = RocksDbStorage::Open(dir.File("db"));
    ASSERT_TRUE(db.ok());
    for (uint64_t s = 1; s <= 50; ++s) {
      (*db)->scan_log().Append("m", {"r", s}, "f", [&](StatusOr<AppendResult> r) { ok += r.ok(); });
    }
  }
  EXPECT_EQ(ok.load(), 50);
  auto db = RocksDbStorage::Open(dir.File("db"));
  ASSERT_TRUE(db.ok());
  EXPECT_EQ(*(*db)->scan_log().LastPosition("m"), 50u);
}

}  // namespace
}  // namespace mapserver::storage
