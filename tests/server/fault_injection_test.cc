// Storage faults under the map runtime, injected by storage/fault_injection.h around the real
// RocksDB storage of a data folder: a failed sync of an append, a full disk during a flush, a
// flush torn by a crash, slow writes. Each scenario checks what the robots were told and what a
// restart finds. The scans are SYNTHETIC walls (tests/server/server_test_util.h), identified in
// the scan log by their index.
#include "storage/fault_injection.h"

#include <gtest/gtest.h>

// GCC 12 reports a false -Wrestrict inside std::string's assignment from a literal when inlined
// (GCC bug 105329), in TestMap since this file has more callers of it.
#pragma GCC diagnostic ignored "-Wrestrict"

#include <chrono>
#include <map>
#include <memory>
#include <span>
#include <string>
#include <thread>
#include <utility>
#include <vector>

#include "server/data_dir.h"
#include "server/map_runtime.h"
#include "storage/ack_ledger.h"
#include "storage/memory_storage.h"
#include "storage/rocksdb_storage.h"
#include "tests/server/server_test_util.h"
#include "tests/storage/storage_test_util.h"
#include "tests/testdata/testdata.h"

namespace mapserver {
namespace {

using storage::FaultInjectionMapStore;
using storage::FaultInjectionScanLog;
using storage::FaultSwitches;
using testing::AllCells;
using testing::WallScan;

constexpr char kMap[] = "m";
constexpr char kRobot[] = "robot-1";

// SYNTHETIC scan `i` (1, 2, ...): a wall seen from a sensor that moves 0.4 m per scan along x
// and sways in y, its left half static or moving by turns, so that scans change overlapping
// blocks and cells get break points.
testing::SyntheticScan Wall(uint64_t i) {
  const double x = 0.4 * static_cast<double>(i);
  const double y = (i % 3 == 0) ? 0.5 : (i % 3 == 1 ? -0.5 : 0.0);
  return WallScan({x, y, 0.0}, i % 2 == 0 ? DynamicType::kStatic : DynamicType::kMoving, DynamicType::kStatic, 0.1);
}
std::string FrameBytes(uint64_t i) { return "wall " + std::to_string(i); }
uint64_t ScanOf(std::string_view bytes) { return std::stoull(std::string(bytes.substr(5))); }

MapRuntime::Options RuntimeOptions(const std::string& data_dir) {
  MapRuntime::Options options;
  options.data_dir = data_dir;
  options.flush_interval_s = 0;  // flushed by hand
  return options;
}

NewMap TestMap() {
  NewMap map;
  map.map_id = kMap;
  map.origin = GeodeticOrigin{49.0, 8.4, 110.0};
  return map;
}

// The data folder's RocksDB storage with the fault wrappers around its log and map store.
struct FaultyStorage {
  testdata::TempDir dir;
  std::unique_ptr<storage::RocksDbStorage> db;
  FaultSwitches faults;
  std::unique_ptr<FaultInjectionScanLog> log;
  std::unique_ptr<FaultInjectionMapStore> store;

  // (Re)opens the database from disk, with fresh wrappers over it.
  void Open() {
    log.reset();
    store.reset();
    db.reset();
    auto opened = OpenDataDirStorage(dir.path(), storage::WalRecovery::kPointInTime);
    ASSERT_TRUE(opened.ok()) << opened.status().ToString();
    db = std::move(*opened);
    log = std::make_unique<FaultInjectionScanLog>(db->scan_log(), faults);
    store = std::make_unique<FaultInjectionMapStore>(db->map_store(), faults);
  }
  // A runtime on the wrappers (faults apply) or on the database itself (what a restart finds).
  std::unique_ptr<MapRuntime> Runtime(bool through_faults, const MapRuntime::Options& options) {
    MapRuntime::Stores stores{.scan_log = through_faults ? static_cast<storage::ScanLog&>(*log) : db->scan_log(),
                              .map_store = through_faults ? static_cast<storage::MapStore&>(*store) : db->map_store(),
                              .robot_store = db->robot_store(),
                              .ack_ledger = db->ack_ledger()};
    auto runtime = MapRuntime::Open(options, std::move(stores));
    EXPECT_TRUE(runtime.ok()) << runtime.status().ToString();
    return runtime.ok() ? std::move(*runtime) : nullptr;
  }
  std::unique_ptr<MapRuntime> Runtime(bool through_faults) { return Runtime(through_faults, RuntimeOptions(dir.path())); }
};

// Logs scan `i` as robot-1's frame `i`, integrates it and reports it, as the pipeline does.
storage::LogPosition LogAndIntegrate(MapRuntime& runtime, uint64_t i) {
  auto appended = storage::AppendAndWait(runtime.scan_log(), kMap, {kRobot, i}, FrameBytes(i));
  EXPECT_TRUE(appended.ok()) << appended.status().ToString();
  if (!appended.ok()) return 0;
  auto handle = runtime.FindMap(kMap);
  EXPECT_TRUE(handle.ok());
  if (!handle.ok()) return 0;
  const mapping::IntegrationStats stats = (*handle)->map().Integrate(Wall(i).Input());
  runtime.OnIntegrated(kMap, stats.scan, appended->position);
  return appended->position;
}

// A runtime on the in-memory stores with the test map, no faults: what a faulty run must
// recover to.
struct ReferenceRuntime {
  storage::InMemoryScanLog log;
  storage::InMemoryMapStore store;
  storage::InMemoryRobotStore robots;
  std::unique_ptr<MapRuntime> runtime;

  void Open() {
    auto opened = MapRuntime::Open(RuntimeOptions(""), {.scan_log = log, .map_store = store, .robot_store = robots});
    ASSERT_TRUE(opened.ok()) << opened.status().ToString();
    runtime = std::move(*opened);
    ASSERT_TRUE(runtime->CreateMap(TestMap()).ok());
  }
  const mapping::MultiClassMap& map() const { return (*runtime->FindMap(kMap))->map(); }
};

// Replays the logged frames after the applied position through the same integration; returns
// the scan numbers replayed.
std::vector<uint64_t> Replay(MapRuntime& runtime) {
  std::vector<uint64_t> replayed;
  const Status status = runtime.ReplayScanLogs([&](MapHandle& map, const storage::LogRecord& record) -> Status {
    replayed.push_back(ScanOf(record.bytes));
    const mapping::IntegrationStats stats = map.map().Integrate(Wall(ScanOf(record.bytes)).Input());
    runtime.OnIntegrated(map.info().map_id, stats.scan, record.position);
    return Status::Ok();
  });
  EXPECT_TRUE(status.ok()) << status.ToString();
  return replayed;
}

// The (robot, seq) of every record in the map's log, in log order.
std::vector<std::pair<std::string, uint64_t>> LoggedFrames(storage::ScanLog& log) {
  std::vector<std::pair<std::string, uint64_t>> frames;
  EXPECT_TRUE(log.Replay(kMap, 0, [&](const storage::LogRecord& r) {
                   frames.emplace_back(r.frame.robot_id, r.frame.seq);
                   return true;
                 }).ok());
  return frames;
}

// ---------------------------------------------------------------------------------------------
// The switches themselves, on the in-memory stores.

TEST(FaultInjectionTest, EachSwitchFailsWhatItSaysAndNothingElse) {
  storage::InMemoryScanLog memory_log;
  storage::InMemoryMapStore memory_store;
  FaultSwitches faults;
  FaultInjectionScanLog log(memory_log, faults);
  FaultInjectionMapStore store(memory_store, faults);
  ASSERT_TRUE(store.CreateMap({kMap, kMap, ""}).ok());

  faults.FailNextSyncs(2);
  for (uint64_t seq : {1, 2}) {
    auto failed = storage::AppendAndWait(log, kMap, {kRobot, seq}, "x");
    EXPECT_EQ(failed.status().code(), StatusCode::kUnavailable);
    EXPECT_EQ(failed.status().message(), "injected sync failure");
  }
  EXPECT_EQ(faults.failed_syncs(), 2u);
  EXPECT_FALSE(memory_log.LastFor(kMap, kRobot)->has_value()) << "a failed append stored its frame";
  EXPECT_EQ(storage::AppendAndWait(log, kMap, {kRobot, 1}, "x")->position, 1u);  // the third goes through

  faults.SetDiskFull(true);
  EXPECT_EQ(storage::AppendAndWait(log, kMap, {kRobot, 2}, "x").status().code(), StatusCode::kResourceExhausted);
  const storage::BlockWrite write{{1, 2, 3}, std::nullopt, 1, 1, "block"};
  EXPECT_EQ(store.Put(kMap, write).code(), StatusCode::kResourceExhausted);
  EXPECT_EQ(store.PutBatch(kMap, std::span(&write, 1), {1, 1, 1}).code(), StatusCode::kResourceExhausted);
  EXPECT_EQ(store.UpdateMap({kMap, kMap, "new"}).code(), StatusCode::kResourceExhausted);
  EXPECT_EQ(log.Release(kMap, 1).code(), StatusCode::kResourceExhausted);
  EXPECT_EQ(faults.refused_writes(), 5u);
  EXPECT_TRUE(store.GetCounters(kMap).ok()) << "reads work on a full disk";
  EXPECT_EQ(LoggedFrames(log).size(), 1u);
  EXPECT_FALSE(memory_store.Get(kMap, {1, 2, 3})->has_value());
  faults.SetDiskFull(false);
  EXPECT_TRUE(store.Put(kMap, write).ok());

  std::vector<storage::BlockWrite> batch;
  for (int32_t x = 0; x < 5; ++x) batch.push_back({{x, 0, 0}, std::nullopt, 2, 1, "torn " + std::to_string(x)});
  faults.TearNextBatch(2);
  EXPECT_EQ(store.PutBatch(kMap, batch, {2, 2, 1}).message(), "injected crash");
  EXPECT_TRUE(faults.crashed());
  for (int32_t x = 0; x < 5; ++x) EXPECT_EQ(memory_store.Get(kMap, {x, 0, 0})->has_value(), x < 2) << x;
  EXPECT_EQ(memory_store.GetCounters(kMap)->scans, 0u) << "the torn batch stored its counters";
  EXPECT_EQ(store.GetCounters(kMap).status().message(), "injected crash");
  EXPECT_EQ(storage::AppendAndWait(log, kMap, {kRobot, 2}, "x").status().message(), "injected crash");
  EXPECT_EQ(log.LastPosition(kMap).status().code(), StatusCode::kUnavailable);
}

TEST(FaultInjectionTest, SlowWritesAreDelayedAndStillStoredInOrder) {
  storage::InMemoryScanLog memory_log;
  FaultSwitches faults;
  FaultInjectionScanLog log(memory_log, faults);
  faults.SetWriteDelay(std::chrono::milliseconds(20));
  const auto start = std::chrono::steady_clock::now();
  for (uint64_t seq = 1; seq <= 3; ++seq) EXPECT_EQ(storage::AppendAndWait(log, kMap, {kRobot, seq}, "x")->position, seq);
  // A lower bound only: each append waited at least its delay.
  EXPECT_GE(std::chrono::steady_clock::now() - start, std::chrono::milliseconds(60));
  EXPECT_EQ(LoggedFrames(log).size(), 3u);
}

// ---------------------------------------------------------------------------------------------
// Scenarios through the runtime.

// a. A failed sync: the robot gets an error, no durable ack, nothing in the log or the ledger.
// The same frame sent again once the fault is gone is stored (not a duplicate: it never was),
// exactly once, and a restart from disk finds it with nothing acknowledged missing.
TEST(FaultInjectionTest, AnAppendWhoseSyncFailedIsNotAcknowledgedAndIsStoredOnceWhenSentAgain) {
  FaultyStorage s;
  ASSERT_NO_FATAL_FAILURE(s.Open());
  {
    auto runtime = s.Runtime(/*through_faults=*/true);
    ASSERT_NE(runtime, nullptr);
    ASSERT_TRUE(runtime->CreateMap(TestMap()).ok());
    s.faults.FailNextSyncs(1);
    auto failed = storage::AppendAndWait(runtime->scan_log(), kMap, {kRobot, 1}, FrameBytes(1));
    ASSERT_FALSE(failed.ok());
    EXPECT_EQ(failed.status().code(), StatusCode::kUnavailable);
    EXPECT_EQ(failed.status().message(), "injected sync failure");
    EXPECT_FALSE(s.db->scan_log().LastFor(kMap, kRobot)->has_value());
    EXPECT_EQ(s.db->ack_ledger()->Snapshot().count({kMap, kRobot}), 0u) << "the ledger holds an unacknowledged frame";

    auto stored = storage::AppendAndWait(runtime->scan_log(), kMap, {kRobot, 1}, FrameBytes(1));
    ASSERT_TRUE(stored.ok()) << stored.status().ToString();
    EXPECT_FALSE(stored->duplicate) << "the frame that failed was reported durable before";
    EXPECT_EQ(stored->position, 1u);
    auto again = storage::AppendAndWait(runtime->scan_log(), kMap, {kRobot, 1}, FrameBytes(1));
    ASSERT_TRUE(again.ok());
    EXPECT_TRUE(again->duplicate);
    EXPECT_EQ(again->position, 1u);
    EXPECT_EQ(s.db->ack_ledger()->Snapshot().at({kMap, kRobot}), 1u);
    ASSERT_TRUE(storage::AppendAndWait(runtime->scan_log(), kMap, {kRobot, 2}, FrameBytes(2)).ok());
    ASSERT_TRUE(runtime->Close().ok());
  }
  ASSERT_NO_FATAL_FAILURE(s.Open());  // from disk
  auto runtime = s.Runtime(/*through_faults=*/false);
  ASSERT_NE(runtime, nullptr);
  EXPECT_TRUE(runtime->lost_frames().empty());
  EXPECT_EQ(runtime->lost_frames_total(), 0u);
  using Frame = std::pair<std::string, uint64_t>;
  EXPECT_EQ(LoggedFrames(runtime->scan_log()), (std::vector<Frame>{{kRobot, 1}, {kRobot, 2}}));
  EXPECT_EQ(Replay(*runtime), (std::vector<uint64_t>{1, 2}));
}

// b. A full disk during a flush: Flush says RESOURCE_EXHAUSTED and stores nothing; the map keeps
// its cells, serves them and takes new scans; its blocks stay dirty, so the flush after the disk
// has room again stores everything, and a restart restores exactly the live map.
TEST(FaultInjectionTest, AFlushOnAFullDiskFailsKeepsTheMapServingAndSucceedsOnceThereIsRoom) {
  FaultyStorage s;
  ASSERT_NO_FATAL_FAILURE(s.Open());
  std::vector<mapping::CellReading> live_cells;
  uint64_t live_version = 0;
  uint32_t live_scans = 0;
  storage::LogPosition last_position = 0;
  {
    auto runtime = s.Runtime(/*through_faults=*/true);
    ASSERT_NE(runtime, nullptr);
    ASSERT_TRUE(runtime->CreateMap(TestMap()).ok());
    auto handle = runtime->FindMap(kMap);
    ASSERT_TRUE(handle.ok());
    mapping::MultiClassMap& map = (*handle)->map();
    for (uint64_t i = 1; i <= 2; ++i) LogAndIntegrate(*runtime, i);
    ASSERT_TRUE(runtime->Flush().ok());
    const storage::MapCounters before = *s.db->map_store().GetCounters(kMap);
    EXPECT_EQ(before.scans, 2u);
    // Frame 4 is logged before the disk fills; scan 3 is integrated then, scan 4 after the failure.
    LogAndIntegrate(*runtime, 3);
    auto logged4 = storage::AppendAndWait(runtime->scan_log(), kMap, {kRobot, 4}, FrameBytes(4));
    ASSERT_TRUE(logged4.ok());
    const std::vector<mapping::CellReading> cells3 = AllCells(map);

    s.faults.SetDiskFull(true);
    const Status full = runtime->Flush();
    EXPECT_EQ(full.code(), StatusCode::kResourceExhausted) << full.ToString();
    EXPECT_GT(s.faults.refused_writes(), 0u);
    EXPECT_EQ(*s.db->map_store().GetCounters(kMap), before) << "a refused flush moved the counters";
    EXPECT_EQ(storage::AppendAndWait(runtime->scan_log(), kMap, {kRobot, 5}, FrameBytes(5)).status().code(),
              StatusCode::kResourceExhausted);
    // Still serving, the same cells; and still integrating.
    const std::vector<mapping::CellReading> after_failure = AllCells(map);
    ASSERT_EQ(after_failure.size(), cells3.size());
    for (size_t c = 0; c < cells3.size(); ++c) {
      ASSERT_TRUE(after_failure[c].cell == cells3[c].cell) << c;
      ASSERT_EQ(after_failure[c].estimate.hits, cells3[c].estimate.hits) << c;
      ASSERT_EQ(after_failure[c].estimate.misses, cells3[c].estimate.misses) << c;
    }
    const mapping::IntegrationStats stats4 = map.Integrate(Wall(4).Input());
    runtime->OnIntegrated(kMap, stats4.scan, logged4->position);
    EXPECT_EQ(map.scan_count(), 4u);
    EXPECT_EQ(runtime->Flush().code(), StatusCode::kResourceExhausted);

    s.faults.SetDiskFull(false);
    const Status flushed = runtime->Flush();
    ASSERT_TRUE(flushed.ok()) << flushed.ToString();
    live_cells = AllCells(map);
    live_version = map.version();
    live_scans = map.scan_count();
    last_position = logged4->position;
    EXPECT_EQ(*s.db->map_store().GetCounters(kMap), (storage::MapCounters{4, live_version, last_position}));
    ASSERT_TRUE(runtime->Close().ok());
  }
  ASSERT_NO_FATAL_FAILURE(s.Open());
  auto runtime = s.Runtime(/*through_faults=*/false);
  ASSERT_NE(runtime, nullptr);
  EXPECT_TRUE(Replay(*runtime).empty()) << "the flush after the full disk left frames to replay";
  auto handle = runtime->FindMap(kMap);
  ASSERT_TRUE(handle.ok());
  EXPECT_EQ((*handle)->map().scan_count(), live_scans);
  EXPECT_EQ((*handle)->map().version(), live_version);
  const std::vector<mapping::CellReading> restored = AllCells((*handle)->map());
  ASSERT_EQ(restored.size(), live_cells.size());
  for (size_t c = 0; c < live_cells.size(); ++c) {
    ASSERT_TRUE(restored[c].cell == live_cells[c].cell) << c;
    EXPECT_EQ(restored[c].estimate.hits, live_cells[c].estimate.hits) << c;
    EXPECT_EQ(restored[c].estimate.misses, live_cells[c].estimate.misses) << c;
    EXPECT_EQ(restored[c].estimate.types.p_moving, live_cells[c].estimate.types.p_moving) << c;
    EXPECT_EQ(restored[c].estimate.last_break_scan, live_cells[c].estimate.last_break_scan) << c;
  }
}

// c. A flush torn by a crash: the batch stores only its first blocks (newer than the stored
// counters), then the process dies without a clean close. The restart restores those blocks and
// the older counters and replays the log after them; blocks that already hold a replayed scan
// skip it (MultiClassMap::Commit), so the map equals, cell by cell, the map built without faults.
TEST(FaultInjectionTest, AFlushTornByACrashRecoversToTheMapBuiltWithoutFaults) {
  constexpr uint64_t kScans = 8;
  constexpr uint64_t kFirstFlush = 4;  // after scan 4 a whole flush
  constexpr size_t kTornBlocks = 5;

  // The reference: the same scans and flushes on the in-memory stores, no faults.
  ReferenceRuntime reference;
  ASSERT_NO_FATAL_FAILURE(reference.Open());
  uint64_t version_at_first_flush = 0;
  for (uint64_t i = 1; i <= kScans; ++i) {
    LogAndIntegrate(*reference.runtime, i);
    if (i == kFirstFlush) {
      ASSERT_TRUE(reference.runtime->Flush().ok());
      version_at_first_flush = reference.store.GetCounters(kMap)->version;
    }
  }
  ASSERT_TRUE(reference.runtime->Flush().ok());
  size_t blocks_of_second_flush = 0;
  ASSERT_TRUE(reference.store
                  .Changes(kMap, version_at_first_flush, [&](const storage::StoredBlock&) { return ++blocks_of_second_flush, true; })
                  .ok());
  ASSERT_GT(blocks_of_second_flush, kTornBlocks) << "the flush would not be torn";
  const mapping::MultiClassMap& reference_map = reference.map();

  FaultyStorage s;
  ASSERT_NO_FATAL_FAILURE(s.Open());
  {
    auto runtime = s.Runtime(/*through_faults=*/true);
    ASSERT_NE(runtime, nullptr);
    ASSERT_TRUE(runtime->CreateMap(TestMap()).ok());
    for (uint64_t i = 1; i <= kScans; ++i) {
      LogAndIntegrate(*runtime, i);
      if (i == kFirstFlush) {
        ASSERT_TRUE(runtime->Flush().ok());
      }
    }
    s.faults.TearNextBatch(kTornBlocks);
    EXPECT_EQ(runtime->Flush().message(), "injected crash");
    EXPECT_TRUE(s.faults.crashed());
    // The crash: the runtime goes away; its closing flush reaches nothing anymore.
  }
  const storage::MapCounters stored = *s.db->map_store().GetCounters(kMap);
  EXPECT_EQ(stored.scans, kFirstFlush) << "the torn batch stored its counters";
  size_t newer_blocks = 0;
  ASSERT_TRUE(s.db->map_store().Changes(kMap, stored.version, [&](const storage::StoredBlock&) { return ++newer_blocks, true; }).ok());
  EXPECT_EQ(newer_blocks, kTornBlocks) << "the torn batch did not leave exactly its first blocks";

  ASSERT_NO_FATAL_FAILURE(s.Open());  // the restart, from disk
  auto runtime = s.Runtime(/*through_faults=*/false);
  ASSERT_NE(runtime, nullptr);
  EXPECT_EQ(Replay(*runtime), (std::vector<uint64_t>{5, 6, 7, 8}));
  auto handle = runtime->FindMap(kMap);
  ASSERT_TRUE(handle.ok());
  const mapping::MultiClassMap& recovered = (*handle)->map();
  EXPECT_EQ(recovered.scan_count(), reference_map.scan_count());
  EXPECT_EQ(recovered.version(), reference_map.version());
  EXPECT_EQ(storage::testing::EncodedBlocks(recovered), storage::testing::EncodedBlocks(reference_map));
  EXPECT_GT(storage::testing::ExpectSameCells(reference_map, recovered), 1000u);
  EXPECT_GT(storage::testing::ExpectSameCells(recovered, reference_map), 1000u);
  // And the next flush stores the recovered map whole.
  ASSERT_TRUE(runtime->Flush().ok());
  EXPECT_EQ(*s.db->map_store().GetCounters(kMap), *reference.store.GetCounters(kMap));
}

// d. The same with a flush written in parts (MapRuntime::Options::flush_part_bytes) and a memory
// budget a quarter of the map: the crash comes after the flush's first part is durable (its
// blocks newer than the counters, which only the last part writes), and the restart, within the
// budget, recovers the map built without faults.
TEST(FaultInjectionTest, AFlushInPartsCrashedAfterItsFirstPartRecoversWithinTheMemoryBudget) {
  constexpr uint64_t kScans = 8;
  constexpr uint64_t kFirstFlush = 4;
  ReferenceRuntime reference;
  ASSERT_NO_FATAL_FAILURE(reference.Open());
  for (uint64_t i = 1; i <= kScans; ++i) LogAndIntegrate(*reference.runtime, i);
  const mapping::MultiClassMap& reference_map = reference.map();

  FaultyStorage s;
  ASSERT_NO_FATAL_FAILURE(s.Open());
  MapRuntime::Options options = RuntimeOptions(s.dir.path());
  options.flush_part_bytes = 1;  // every encode batch of blocks is a part
  options.memory_budget_bytes = reference_map.Stats().memory_bytes / 4;
  {
    auto runtime = s.Runtime(/*through_faults=*/true, options);
    ASSERT_NE(runtime, nullptr);
    ASSERT_TRUE(runtime->CreateMap(TestMap()).ok());
    for (uint64_t i = 1; i <= kScans; ++i) {
      LogAndIntegrate(*runtime, i);
      if (i == kFirstFlush) {
        ASSERT_TRUE(runtime->Flush().ok());
      }
    }
    s.faults.TearNextBatch(0, /*batches_first=*/1);
    EXPECT_EQ(runtime->Flush().message(), "injected crash");
    EXPECT_TRUE(s.faults.crashed());
  }
  const storage::MapCounters stored = *s.db->map_store().GetCounters(kMap);
  EXPECT_EQ(stored.scans, kFirstFlush) << "a part before the last stored the new counters";
  size_t newer_blocks = 0;
  ASSERT_TRUE(s.db->map_store().Changes(kMap, stored.version, [&](const storage::StoredBlock&) { return ++newer_blocks, true; }).ok());
  EXPECT_GT(newer_blocks, 0u) << "the first part was not stored";

  ASSERT_NO_FATAL_FAILURE(s.Open());
  auto runtime = s.Runtime(/*through_faults=*/false, options);
  ASSERT_NE(runtime, nullptr);
  EXPECT_LE(runtime->memory_budget()->used_bytes(), options.memory_budget_bytes);
  EXPECT_EQ(Replay(*runtime), (std::vector<uint64_t>{5, 6, 7, 8}));
  auto handle = runtime->FindMap(kMap);
  ASSERT_TRUE(handle.ok());
  const mapping::MultiClassMap& recovered = (*handle)->map();
  EXPECT_EQ(recovered.version(), reference_map.version());
  ASSERT_TRUE(runtime->Flush().ok());
  EXPECT_GT(recovered.Stats().block_evictions, 0u);
  EXPECT_EQ(storage::testing::EncodedBlocks(recovered), storage::testing::EncodedBlocks(reference_map));
  EXPECT_GT(storage::testing::ExpectSameCells(reference_map, recovered), 1000u);
}

}  // namespace
}  // namespace mapserver
