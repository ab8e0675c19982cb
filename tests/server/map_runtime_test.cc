// The map runtime without gRPC: maps and robots survive a restart, flushed cells come back
// bit-exactly, a flush never claims a scan whose log position is unreported, recovery hands the
// replay hook exactly the logged frames after the applied position, and deleting a map drops its
// blocks, log and robots.
#include "server/map_runtime.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <cstdio>
#include <fstream>
#include <string>
#include <vector>

#include "server/core/mapping/block_codec.h"
#include "server/data_dir.h"
#include "server/robot_registry.h"
#include "storage/fault_injection.h"
#include "storage/memory_storage.h"
#include "storage/rocksdb_storage.h"
#include "tests/server/server_test_util.h"
#include "tests/testdata/testdata.h"

namespace mapserver {
namespace {

using testing::AllCells;
using testing::IntegrateReported;
using testing::WallScan;

MapRuntime::Options OptionsFor(const testdata::TempDir& dir) {
  MapRuntime::Options options;
  options.data_dir = dir.path();
  options.flush_interval_s = 0;  // flushed by hand
  return options;
}

std::unique_ptr<MapRuntime> OpenOrDie(const testdata::TempDir& dir) {
  auto runtime = OpenDataDirRuntime(OptionsFor(dir));
  EXPECT_TRUE(runtime.ok()) << runtime.status().ToString();
  return runtime.ok() ? std::move(*runtime) : nullptr;
}

NewMap SimpleMap(const std::string& id) {
  NewMap map;
  map.map_id = id;
  map.origin = GeodeticOrigin{49.0, 8.4, 110.0};
  return map;
}

void ExpectSameCells(const std::vector<mapping::CellReading>& a,
                     const std::vector<mapping::CellReading>& b) {
  ASSERT_EQ(a.size(), b.size());
  for (size_t i = 0; i < a.size(); ++i) {
    ASSERT_TRUE(a[i].cell == b[i].cell) << i;
    EXPECT_EQ(a[i].estimate.reflectance, b[i].estimate.reflectance) << i;
    EXPECT_EQ(a[i].estimate.types.p_static, b[i].estimate.types.p_static) << i;
    EXPECT_EQ(a[i].estimate.types.p_moving, b[i].estimate.types.p_moving) << i;
    EXPECT_EQ(a[i].estimate.last_break_scan, b[i].estimate.last_break_scan) << i;
    EXPECT_EQ(a[i].estimate.hits, b[i].estimate.hits) << i;
    EXPECT_EQ(a[i].estimate.misses, b[i].estimate.misses) << i;
  }
}

TEST(MapRuntimeTest, RealScansFlushedBeforeShutdownComeBackAfterRestart) {
  testdata::TempDir dir;
  const auto frames = testing::KittiFrames(3);
  ASSERT_EQ(frames.size(), 3u);
  std::vector<mapping::CellReading> before;
  uint64_t version_before = 0;
  {
    auto runtime = OpenOrDie(dir);
    ASSERT_NE(runtime, nullptr);
    ASSERT_TRUE(runtime->CreateMap(SimpleMap("kitti00")).ok());
    for (const auto& frame : frames) IntegrateReported(*runtime, "kitti00", testing::InputOf(frame));
    auto handle = runtime->FindMap("kitti00");
    ASSERT_TRUE(handle.ok());
    before = AllCells((*handle)->map());
    version_before = (*handle)->map().version();
    ASSERT_TRUE(runtime->Close().ok());
  }
  ASSERT_GT(before.size(), 10000u);
  auto runtime = OpenOrDie(dir);
  ASSERT_NE(runtime, nullptr);
  auto handle = runtime->FindMap("kitti00");
  ASSERT_TRUE(handle.ok()) << handle.status().ToString();
  EXPECT_EQ((*handle)->map().scan_count(), 3u);
  EXPECT_EQ((*handle)->map().version(), version_before);
  EXPECT_DOUBLE_EQ((*handle)->origin()->lat_deg, 49.0);
  EXPECT_DOUBLE_EQ((*handle)->info().voxel_size_m, kDefaultVoxelSizeM);
  ExpectSameCells(AllCells((*handle)->map()), before);
}

// A node that loads a map while another node flushes it (cluster mode, shared stores) ends, after
// one refresh, with the flushing node's cells and version: the load reads the counters before the
// blocks, so what it reads in between is at least as new as the counters and the refresh reads
// the rest. Both points of the other node's flush are tried: just before the counters are read
// (blocks read first would then be older than the counters, with nothing left to refresh) and
// just after (the blocks are newer than the counters).
TEST(MapRuntimeTest, AMapLoadedWhileAnotherNodeFlushesItMatchesThatNodeAfterOneRefresh) {
  for (const bool flush_before_counters : {true, false}) {
    SCOPED_TRACE(flush_before_counters ? "flushed just before the counters are read"
                                       : "flushed just after the counters are read");
    storage::InMemoryScanLog log;
    storage::InMemoryMapStore store;
    storage::InMemoryRobotStore robots;
    MapRuntime::Options options;
    options.flush_interval_s = 0;  // flushed by hand
    auto writer = MapRuntime::Open(options, {.scan_log = log, .map_store = store, .robot_store = robots});
    ASSERT_TRUE(writer.ok()) << writer.status().ToString();
    ASSERT_TRUE((*writer)->CreateMap(SimpleMap("m")).ok());
    // SYNTHETIC: wall scans from three sensor places, so each flush changes other blocks.
    IntegrateReported(**writer, "m", WallScan({0, 0, 0}, DynamicType::kStatic, DynamicType::kMoving).Input());
    ASSERT_TRUE((*writer)->Flush().ok());
    const auto flush_more = [&] {
      IntegrateReported(**writer, "m", WallScan({0, 8, 0}, DynamicType::kMoving, DynamicType::kStatic).Input());
      IntegrateReported(**writer, "m", WallScan({3, -8, 0}, DynamicType::kStatic, DynamicType::kStatic).Input());
      ASSERT_TRUE((*writer)->Flush().ok());
    };
    storage::FaultSwitches faults;
    storage::FaultInjectionMapStore racing_store(store, faults);
    if (flush_before_counters) {
      faults.AroundNextCountersRead(flush_more, nullptr);
    } else {
      faults.AroundNextCountersRead(nullptr, flush_more);
    }
    auto reader = MapRuntime::Open(options, {.scan_log = log, .map_store = racing_store, .robot_store = robots});
    ASSERT_TRUE(reader.ok()) << reader.status().ToString();
    auto written = (*writer)->FindMap("m");
    auto read = (*reader)->FindMap("m");
    ASSERT_TRUE(written.ok() && read.ok());
    ASSERT_EQ((*written)->map().scan_count(), 3u) << "the other node's flush ran during the load";
    ASSERT_TRUE((*reader)->SetWriter(**read, false).ok());
    ASSERT_TRUE((*reader)->RefreshFromStore(**read).ok());
    EXPECT_EQ((*read)->map().scan_count(), 3u);
    EXPECT_EQ((*read)->map().version(), (*written)->map().version());
    ExpectSameCells(AllCells((*read)->map()), AllCells((*written)->map()));
    ASSERT_TRUE((*reader)->Close().ok());
    ASSERT_TRUE((*writer)->Close().ok());
  }
}

// Stored counters only grow. A store that answers older ones than a node's copy (a NATS server
// that lags or recovers answered "no counters") must not set the copy back: a takeover on it
// would replay the frames the copy holds a second time. The refresh is refused as UNAVAILABLE
// (the next claim reads again) and the copy stays as it was.
TEST(MapRuntimeTest, ARefreshRefusesCountersOlderThanTheNodesCopy) {
  storage::InMemoryScanLog log;
  storage::InMemoryMapStore store;
  storage::InMemoryRobotStore robots;
  MapRuntime::Options options;
  options.flush_interval_s = 0;  // flushed by hand
  auto writer = MapRuntime::Open(options, {.scan_log = log, .map_store = store, .robot_store = robots});
  ASSERT_TRUE(writer.ok()) << writer.status().ToString();
  ASSERT_TRUE((*writer)->CreateMap(SimpleMap("m")).ok());
  // SYNTHETIC: wall scans (tests/server/server_test_util.h).
  IntegrateReported(**writer, "m", WallScan({0, 0, 0}, DynamicType::kStatic, DynamicType::kMoving).Input());
  IntegrateReported(**writer, "m", WallScan({0, 8, 0}, DynamicType::kMoving, DynamicType::kStatic).Input());
  ASSERT_TRUE((*writer)->Flush().ok());
  ASSERT_TRUE((*writer)->Close().ok());
  storage::FaultSwitches faults;
  storage::FaultInjectionMapStore lagging_store(store, faults);
  auto reader = MapRuntime::Open(options, {.scan_log = log, .map_store = lagging_store, .robot_store = robots});
  ASSERT_TRUE(reader.ok()) << reader.status().ToString();
  auto read = (*reader)->FindMap("m");
  ASSERT_TRUE(read.ok());
  ASSERT_TRUE((*reader)->SetWriter(**read, false).ok());
  const uint64_t version = (*read)->map().version();
  const storage::LogPosition applied = (*reader)->applied_position(**read);
  ASSERT_EQ((*read)->map().scan_count(), 2u);
  const auto cells = AllCells((*read)->map());
  faults.SetCountersAnsweredAbsent(true);
  for (const bool always : {false, true}) {
    const Status refreshed = (*reader)->RefreshFromStore(**read, always);
    EXPECT_EQ(refreshed.code(), StatusCode::kUnavailable) << refreshed.ToString();
    EXPECT_NE(refreshed.message().find("older than this node's copy"), std::string::npos) << refreshed.ToString();
  }
  EXPECT_EQ((*read)->map().version(), version);
  EXPECT_EQ((*read)->map().scan_count(), 2u);
  EXPECT_EQ((*reader)->applied_position(**read), applied);
  ExpectSameCells(AllCells((*read)->map()), cells);
  faults.SetCountersAnsweredAbsent(false);  // the server answers right again
  EXPECT_TRUE((*reader)->RefreshFromStore(**read, true).ok());
  EXPECT_EQ((*read)->map().version(), version);
  ASSERT_TRUE((*reader)->Close().ok());
}

// A runtime works on whatever stores it is given: on the in-memory ones (no database, no data
// folder), what one runtime flushed a second runtime on the same stores finds (the map, its
// settings, cells and counters, the robot and its token), and the frame that was logged but
// never integrated is handed to its replay.
TEST(MapRuntimeTest, ASecondRuntimeOnTheSameInMemoryStoresFindsTheMapAndItsCounters) {
  storage::InMemoryScanLog log;
  storage::InMemoryMapStore store;
  storage::InMemoryRobotStore robots;
  const auto stores = [&] { return MapRuntime::Stores{.scan_log = log, .map_store = store, .robot_store = robots}; };
  MapRuntime::Options options;
  options.flush_interval_s = 0;  // flushed by hand
  // SYNTHETIC: a wall scan (tests/server/server_test_util.h).
  const auto scan = WallScan({0, 0, 0}, DynamicType::kStatic, DynamicType::kMoving);
  std::vector<mapping::CellReading> before;
  uint64_t version_before = 0;
  std::string token;
  {
    auto runtime = MapRuntime::Open(options, stores());
    ASSERT_TRUE(runtime.ok()) << runtime.status().ToString();
    ASSERT_TRUE((*runtime)->CreateMap(SimpleMap("m")).ok());
    auto robot = (*runtime)->RegisterRobot("robot-1", "m", RegisteredRobotRole::kMapper);
    ASSERT_TRUE(robot.ok()) << robot.status().ToString();
    token = robot->token;
    auto handle = (*runtime)->FindMap("m");
    ASSERT_TRUE(handle.ok());
    for (uint64_t seq = 1; seq <= 3; ++seq) {
      auto appended = storage::AppendAndWait((*runtime)->scan_log(), "m", {"robot-1", seq}, "frame " + std::to_string(seq));
      ASSERT_TRUE(appended.ok()) << appended.status().ToString();
      if (seq == 3) break;  // acknowledged, not integrated
      const auto stats = (*handle)->map().Integrate(scan.Input());
      (*runtime)->OnIntegrated("m", stats.scan, appended->position);
    }
    ASSERT_TRUE((*runtime)->Flush().ok());
    before = AllCells((*handle)->map());
    version_before = (*handle)->map().version();
    ASSERT_TRUE((*runtime)->Close().ok());
  }
  ASSERT_GT(before.size(), 100u);
  auto counters = store.GetCounters("m");
  ASSERT_TRUE(counters.ok()) << counters.status().ToString();
  EXPECT_EQ(counters->scans, 2u);
  EXPECT_EQ(counters->version, version_before);
  EXPECT_EQ(counters->applied, 2u);

  auto runtime = MapRuntime::Open(options, stores());
  ASSERT_TRUE(runtime.ok()) << runtime.status().ToString();
  ASSERT_EQ((*runtime)->ListMaps().size(), 1u);
  auto handle = (*runtime)->FindMap("m");
  ASSERT_TRUE(handle.ok()) << handle.status().ToString();
  EXPECT_DOUBLE_EQ((*handle)->origin()->lat_deg, 49.0);
  EXPECT_EQ((*handle)->map().scan_count(), 2u);
  EXPECT_EQ((*handle)->map().version(), version_before);
  ExpectSameCells(AllCells((*handle)->map()), before);
  std::vector<std::string> replayed;
  ASSERT_TRUE((*runtime)
                  ->ReplayScanLogs([&](MapHandle&, const storage::LogRecord& record) {
                    replayed.push_back(std::string(record.bytes));
                    return Status::Ok();
                  })
                  .ok());
  EXPECT_EQ(replayed, std::vector<std::string>{"frame 3"});
  ASSERT_TRUE((*runtime)->FindRobotByToken(token).has_value());
  EXPECT_EQ((*runtime)->FindRobotByToken(token)->robot_id, "robot-1");
  ASSERT_TRUE((*runtime)->Close().ok());
}

TEST(MapRuntimeTest, AFlushWaitsUntilEveryScanIsReported) {
  testdata::TempDir dir;
  auto runtime = OpenOrDie(dir);
  ASSERT_NE(runtime, nullptr);
  ASSERT_TRUE(runtime->CreateMap(SimpleMap("m")).ok());
  auto handle = runtime->FindMap("m");
  ASSERT_TRUE(handle.ok());
  const auto scan = WallScan({0, 0, 0}, DynamicType::kStatic, DynamicType::kStatic);
  const mapping::IntegrationStats stats = (*handle)->map().Integrate(scan.Input());
  ASSERT_TRUE(runtime->Flush().ok());
  auto counters = runtime->map_store().GetCounters("m");
  ASSERT_TRUE(counters.ok());
  EXPECT_EQ(counters->scans, 0u) << "counters claimed an unreported scan";

  runtime->OnIntegrated("m", stats.scan, 7);
  ASSERT_TRUE(runtime->Flush().ok());
  counters = runtime->map_store().GetCounters("m");
  ASSERT_TRUE(counters.ok());
  EXPECT_EQ(counters->scans, 1u);
  EXPECT_EQ(counters->version, stats.version);
  EXPECT_EQ(counters->applied, 7u);
  // The blocks given back by the deferred flush were stored by the second one.
  size_t stored = 0;
  ASSERT_TRUE(runtime->map_store()
                  .Changes("m", 0, [&](const storage::StoredBlock& block) {
                    ++stored;
                    EXPECT_EQ(block.applied, 7u);
                    return true;
                  })
                  .ok());
  EXPECT_EQ(stored, (*handle)->map().Stats().blocks);
}

TEST(MapRuntimeTest, RecoveryReplaysExactlyTheLoggedFramesAfterTheAppliedPosition) {
  testdata::TempDir dir;
  const auto scan = WallScan({0, 0, 0}, DynamicType::kStatic, DynamicType::kMoving);
  {
    auto runtime = OpenOrDie(dir);
    ASSERT_NE(runtime, nullptr);
    ASSERT_TRUE(runtime->CreateMap(SimpleMap("m")).ok());
    std::vector<storage::LogPosition> positions;
    for (uint64_t seq = 1; seq <= 3; ++seq) {
      auto appended = storage::AppendAndWait(runtime->scan_log(), "m", {"robot-1", seq},
                                             "frame " + std::to_string(seq));
      ASSERT_TRUE(appended.ok()) << appended.status().ToString();
      positions.push_back(appended->position);
    }
    // The "pipeline" integrated frames 1 and 2; frame 3 was acknowledged but not integrated.
    auto handle = runtime->FindMap("m");
    ASSERT_TRUE(handle.ok());
    for (int i = 0; i < 2; ++i) {
      const auto stats = (*handle)->map().Integrate(scan.Input());
      runtime->OnIntegrated("m", stats.scan, positions[static_cast<size_t>(i)]);
    }
    ASSERT_TRUE(runtime->Close().ok());
  }
  auto runtime = OpenOrDie(dir);
  ASSERT_NE(runtime, nullptr);
  std::vector<std::string> replayed;
  const Status replay = runtime->ReplayScanLogs(
      [&](MapHandle& map, const storage::LogRecord& record) -> Status {
        replayed.push_back(std::string(record.bytes));
        EXPECT_EQ(record.frame.robot_id, "robot-1");
        const auto stats = map.map().Integrate(scan.Input());
        runtime->OnIntegrated(map.info().map_id, stats.scan, record.position);
        return Status::Ok();
      });
  ASSERT_TRUE(replay.ok()) << replay.ToString();
  EXPECT_EQ(replayed, std::vector<std::string>{"frame 3"});
  auto handle = runtime->FindMap("m");
  ASSERT_TRUE(handle.ok());
  EXPECT_EQ((*handle)->map().scan_count(), 3u);
  // After the next flush nothing is left to replay.
  ASSERT_TRUE(runtime->Flush().ok());
  size_t left = 0;
  ASSERT_TRUE(runtime->scan_log()
                  .Replay("m", 1, [&](const storage::LogRecord&) { return ++left, true; })
                  .ok());
  EXPECT_EQ(left, 0u);
  auto last = runtime->scan_log().LastFor("m", "robot-1");
  ASSERT_TRUE(last.ok());
  EXPECT_EQ(last->value_or(0), 3u);
}

TEST(MapRuntimeTest, RobotsPersistAndDeletingAMapDropsItsBlocksLogAndRobots) {
  testdata::TempDir dir;
  std::string token;
  {
    auto runtime = OpenOrDie(dir);
    ASSERT_NE(runtime, nullptr);
    ASSERT_TRUE(runtime->CreateMap(SimpleMap("a")).ok());
    ASSERT_TRUE(runtime->CreateMap(SimpleMap("b")).ok());
    auto robot = runtime->RegisterRobot("r1", "a", RegisteredRobotRole::kMapper);
    ASSERT_TRUE(robot.ok()) << robot.status().ToString();
    EXPECT_EQ(robot->token.size(), 4u + 64u);  // "ms1_" + 256 random bits in hex
    EXPECT_EQ(robot->token.rfind("ms1_", 0), 0u);
    token = robot->token;
    ASSERT_TRUE(runtime->RegisterRobot("viewer", "b", RegisteredRobotRole::kViewer).ok());
    IntegrateReported(*runtime, "a", WallScan({0, 0, 0}, DynamicType::kStatic, DynamicType::kStatic).Input());
    ASSERT_TRUE(storage::AppendAndWait(runtime->scan_log(), "a", {"r1", 1}, "x").ok());
  }
  auto runtime = OpenOrDie(dir);
  ASSERT_NE(runtime, nullptr);
  auto robots = runtime->ListRobots("");
  ASSERT_TRUE(robots.ok());
  ASSERT_EQ(robots->size(), 2u);
  EXPECT_EQ((*robots)[0].registration.robot_id, "r1");
  // The token still identifies the robot after a restart, though the store holds only its hash.
  ASSERT_TRUE(runtime->FindRobotByToken(token).has_value());
  EXPECT_EQ(runtime->FindRobotByToken(token)->robot_id, "r1");
  EXPECT_FALSE(runtime->FindRobotByToken(token + "x").has_value());
  EXPECT_EQ((*robots)[0].last_durable_seq, 1u);
  EXPECT_EQ((*robots)[1].registration.role, RegisteredRobotRole::kViewer);

  ASSERT_TRUE(runtime->DeleteMap("a").ok());
  EXPECT_EQ(runtime->FindMap("a").status().code(), StatusCode::kNotFound);
  EXPECT_EQ(runtime->map_store().GetMap("a").status().code(), StatusCode::kNotFound);
  robots = runtime->ListRobots("");
  ASSERT_TRUE(robots.ok());
  ASSERT_EQ(robots->size(), 1u);
  EXPECT_EQ((*robots)[0].registration.map_id, "b");
  size_t left = 0;
  ASSERT_TRUE(runtime->scan_log()
                  .Replay("a", 1, [&](const storage::LogRecord&) { return ++left, true; })
                  .ok());
  EXPECT_EQ(left, 0u);
  // The id is free again, for an empty map.
  ASSERT_TRUE(runtime->CreateMap(SimpleMap("a")).ok());
  auto handle = runtime->FindMap("a");
  ASSERT_TRUE(handle.ok());
  EXPECT_EQ((*handle)->map().Stats().blocks, 0u);
}

TEST(MapRuntimeTest, CreateMapValidatesEveryField) {
  testdata::TempDir dir;
  auto runtime = OpenOrDie(dir);
  ASSERT_NE(runtime, nullptr);
  const auto error_of = [&](const NewMap& map) {
    auto created = runtime->CreateMap(map);
    return created.ok() ? std::string("ok") : created.status().message();
  };
  NewMap map = SimpleMap("");
  EXPECT_EQ(error_of(map), "map_id: required");
  map.map_id = std::string(65, 'a');
  EXPECT_EQ(error_of(map), "map_id: at most 64 characters, got 65");
  map.map_id = "bad/id";
  EXPECT_EQ(error_of(map), "map_id: character 3 is not one of [A-Za-z0-9_.-]");
  map = SimpleMap("m");
  map.origin->lat_deg = 91;
  EXPECT_EQ(error_of(map).rfind("origin.lat_deg: must lie in [-90, 90]", 0), 0u);
  map = SimpleMap("m");
  map.origin->lon_deg = -181;
  EXPECT_EQ(error_of(map).rfind("origin.lon_deg:", 0), 0u);
  map = SimpleMap("m");
  map.voxel_size_m = 0.01;
  EXPECT_EQ(error_of(map).rfind("voxel_size_m:", 0), 0u);
  map.voxel_size_m = 3;
  EXPECT_EQ(error_of(map).rfind("voxel_size_m:", 0), 0u);
  map = SimpleMap("m");
  map.max_range_m = -1;
  EXPECT_EQ(error_of(map).rfind("max_range_m:", 0), 0u);
  map = SimpleMap("m");
  map.osm_path = dir.File("missing.osm");
  auto missing = runtime->CreateMap(map);
  EXPECT_EQ(missing.status().code(), StatusCode::kNotFound);
  EXPECT_EQ(missing.status().message().rfind("osm_path: cannot read", 0), 0u);
  for (const char* not_an_id : {".", "..", ".hidden", "-rf", "_x"}) {
    map = SimpleMap(not_an_id);
    EXPECT_EQ(error_of(map), "map_id: must start with a letter or a digit") << not_an_id;
  }
  map = SimpleMap("m");
  map.origin.reset();
  map.osm_path = dir.File("any.osm");
  EXPECT_EQ(error_of(map).rfind("origin: required with osm_path", 0), 0u);
  map = SimpleMap("m.1_x-Y");
  map.voxel_size_m = 0.5;
  auto created = runtime->CreateMap(map);
  ASSERT_TRUE(created.ok()) << created.status().ToString();
  EXPECT_DOUBLE_EQ(created->voxel_size_m, 0.5);
  EXPECT_DOUBLE_EQ(created->max_range_m, kDefaultMaxRangeM);
  auto again = runtime->CreateMap(map);
  EXPECT_EQ(again.status().code(), StatusCode::kAlreadyExists);
  EXPECT_EQ(again.status().message(), "map_id: map \"m.1_x-Y\" already exists");
}

// The robot store of a data folder, read after the runtime closed.
std::vector<storage::RobotRecord> StoredRobots(const testdata::TempDir& dir) {
  auto db = storage::RocksDbStorage::Open(dir.File("db"));
  EXPECT_TRUE(db.ok()) << db.status().ToString();
  if (!db.ok()) return {};
  auto robots = (*db)->robot_store().List();
  EXPECT_TRUE(robots.ok()) << robots.status().ToString();
  return robots.ok() ? *robots : std::vector<storage::RobotRecord>{};
}

// Every byte of every file under `folder`.
std::string AllBytesUnder(const std::string& folder) {
  std::string bytes;
  for (const auto& entry : std::filesystem::recursive_directory_iterator(folder)) {
    if (!entry.is_regular_file()) continue;
    auto text = testdata::ReadFile(entry.path().string());
    if (text.ok()) bytes += *text;
  }
  return bytes;
}

// Tokens at rest: the robot store holds salted hashes, never a token (and no robots.json is
// written); a rotated token replaces the old one, a revoked robot's token stops working; both
// end the robot's open sessions.
TEST(MapRuntimeTest, RobotTokensAreStoredAsSaltedHashesAndCanBeRotatedAndRevoked) {
  testdata::TempDir dir;
  std::string token;
  {
    auto runtime = OpenOrDie(dir);
    ASSERT_NE(runtime, nullptr);
    ASSERT_TRUE(runtime->CreateMap(SimpleMap("a")).ok());
    auto robot = runtime->RegisterRobot("r1", "a", RegisteredRobotRole::kMapper);
    ASSERT_TRUE(robot.ok());
    token = robot->token;
    ASSERT_TRUE(runtime->Close().ok());
  }
  EXPECT_FALSE(std::filesystem::exists(dir.File("robots.json")));
  // No part of the token in any file of the database (the record is in its write-ahead log).
  const std::string database = AllBytesUnder(dir.File("db"));
  ASSERT_NE(database.find("token_sha256"), std::string::npos) << "the record is not in the files read";
  EXPECT_EQ(database.find(token.substr(4, 16)), std::string::npos);
  const std::vector<storage::RobotRecord> stored = StoredRobots(dir);
  ASSERT_EQ(stored.size(), 1u);
  EXPECT_EQ(stored[0].map_id, "a");
  EXPECT_EQ(stored[0].robot_id, "r1");
  EXPECT_EQ(stored[0].value.find(token), std::string::npos) << stored[0].value;
  EXPECT_EQ(stored[0].value.find(token.substr(4, 16)), std::string::npos);
  EXPECT_NE(stored[0].value.find("token_sha256"), std::string::npos);

  auto runtime = OpenOrDie(dir);
  ASSERT_NE(runtime, nullptr);
  ASSERT_TRUE(runtime->FindRobotByToken(token).has_value());
  const uint64_t generation = runtime->FindRobotByToken(token)->generation;
  int ended = 0;
  const uint64_t ender = runtime->AddSessionEnder("a", "r1", [&] { ++ended; });
  auto rotated = runtime->RotateRobotToken("a", "r1");
  ASSERT_TRUE(rotated.ok()) << rotated.status().ToString();
  EXPECT_EQ(ended, 1);
  EXPECT_GT(rotated->registration.generation, generation);  // also after the restart
  EXPECT_FALSE(runtime->FindRobotByToken(token).has_value());
  ASSERT_TRUE(runtime->FindRobotByToken(rotated->token).has_value());
  ASSERT_TRUE(runtime->RevokeRobot("a", "r1").ok());
  EXPECT_EQ(ended, 2);
  EXPECT_FALSE(runtime->FindRobotByToken(rotated->token).has_value());
  EXPECT_EQ(runtime->RevokeRobot("a", "r1").code(), StatusCode::kNotFound);
  EXPECT_EQ(runtime->RotateRobotToken("a", "nobody").status().code(), StatusCode::kNotFound);
  EXPECT_EQ(runtime->RotateRobotToken("nomap", "r1").status().code(), StatusCode::kNotFound);
  runtime->RemoveSessionEnder(ender);
  ASSERT_TRUE(runtime->Close().ok());
  runtime.reset();
  EXPECT_TRUE(StoredRobots(dir).empty()) << "the revoked robot is still stored";
}

// The robots.json of earlier versions, in both its forms (salted hashes; the oldest, raw
// tokens), is imported into the empty robot store at start: the robots keep their tokens, the
// file becomes robots.json.migrated without any raw token, the robots of deleted maps are
// dropped. The next start reads the robots from the store (the file may be gone), and a
// robots.json put back later is not imported again.
TEST(MapRuntimeTest, ARobotsFileOfEarlierVersionsIsImportedOnceAndRenamed) {
  testdata::TempDir dir;
  {
    auto runtime = OpenOrDie(dir);  // a database with the map, no robot yet
    ASSERT_NE(runtime, nullptr);
    ASSERT_TRUE(runtime->CreateMap(SimpleMap("a")).ok());
    ASSERT_TRUE(runtime->Close().ok());
  }
  const std::string salt = "00112233445566778899aabbccddeeff";
  const std::string hashed_token = "ms1_" + std::string(64, '7');
  const std::string raw_token = "0123456789abcdef0123456789abcdef";
  const std::string robots_file = dir.File("robots.json");
  const std::string migrated_file = dir.File("robots.json.migrated");
  ASSERT_TRUE(testdata::WriteFile(
                  robots_file,
                  R"({"robots": [{"robot_id": "hashed", "map_id": "a", "role": "viewer", "salt": ")" + salt +
                      R"(", "token_sha256": ")" + SaltedTokenHash(salt, hashed_token) +
                      R"(", "registered_timestamp_s": 2.5},)"
                      R"( {"robot_id": "legacy", "map_id": "a", "role": "mapper", "token": ")" + raw_token +
                      R"(", "registered_timestamp_s": 1.0},)"
                      R"( {"robot_id": "orphan", "map_id": "deleted", "role": "mapper", "token": "x",)"
                      R"( "registered_timestamp_s": 1.0}]})")
                  .ok());
  std::string new_token;
  {
    auto runtime = OpenOrDie(dir);
    ASSERT_NE(runtime, nullptr);
    const auto hashed = runtime->FindRobotByToken(hashed_token);
    ASSERT_TRUE(hashed.has_value());
    EXPECT_EQ(hashed->robot_id, "hashed");
    EXPECT_EQ(hashed->role, RegisteredRobotRole::kViewer);
    EXPECT_DOUBLE_EQ(hashed->registered_timestamp_s, 2.5);
    ASSERT_TRUE(runtime->FindRobotByToken(raw_token).has_value());
    EXPECT_EQ(runtime->FindRobotByToken(raw_token)->robot_id, "legacy");
    EXPECT_EQ(runtime->ListRobots("")->size(), 2u);  // not the robot of the deleted map
    EXPECT_FALSE(std::filesystem::exists(robots_file));
    auto migrated = testdata::ReadFile(migrated_file);
    ASSERT_TRUE(migrated.ok()) << migrated.status().ToString();
    EXPECT_EQ(migrated->find(raw_token), std::string::npos) << *migrated;
    EXPECT_NE(migrated->find("legacy"), std::string::npos) << *migrated;
    auto added = runtime->RegisterRobot("new", "a", RegisteredRobotRole::kMapper);
    ASSERT_TRUE(added.ok());
    new_token = added->token;
    ASSERT_TRUE(runtime->Close().ok());
  }
  EXPECT_EQ(StoredRobots(dir).size(), 3u);
  EXPECT_FALSE(std::filesystem::exists(robots_file)) << "a robots file was written again";

  // The file is not needed anymore, and one put back is not imported.
  ASSERT_TRUE(std::filesystem::remove(migrated_file));
  ASSERT_TRUE(testdata::WriteFile(robots_file, R"({"robots": [{"robot_id": "intruder", "map_id": "a", "role": "mapper",)"
                                               R"( "token": "intruder-token-0123456789", "registered_timestamp_s": 1.0}]})")
                  .ok());
  auto runtime = OpenOrDie(dir);
  ASSERT_NE(runtime, nullptr);
  for (const std::string& t : {hashed_token, raw_token, new_token}) EXPECT_TRUE(runtime->FindRobotByToken(t).has_value()) << t;
  EXPECT_FALSE(runtime->FindRobotByToken("intruder-token-0123456789").has_value());
  EXPECT_EQ(runtime->ListRobots("")->size(), 3u);
  EXPECT_TRUE(std::filesystem::exists(robots_file)) << "left as it is";
  EXPECT_FALSE(std::filesystem::exists(migrated_file));
}

// A data folder whose database is gone is refused while something in it shows there was one:
// robots.json (the earlier versions' message, word for word), robots.json.migrated, or the
// ledger that is created with the database. A first start whose database could not be created
// leaves no ledger behind, so it does not look like a lost database afterwards.
TEST(MapRuntimeTest, AMissingDatabaseIsRefusedWhileTheFolderShowsThatItHadOne) {
  testdata::TempDir dir;
  {
    auto runtime = OpenOrDie(dir);
    ASSERT_NE(runtime, nullptr);
    ASSERT_TRUE(runtime->CreateMap(SimpleMap("a")).ok());
    ASSERT_TRUE(runtime->RegisterRobot("r1", "a", RegisteredRobotRole::kMapper).ok());
    ASSERT_TRUE(runtime->Close().ok());
  }
  std::filesystem::remove_all(dir.File("db"));
  auto refused = OpenDataDirRuntime(OptionsFor(dir));
  ASSERT_EQ(refused.status().code(), StatusCode::kFailedPrecondition) << refused.status().ToString();
  EXPECT_NE(refused.status().message().find("is missing or empty but acked.ledger shows that it existed"),
            std::string::npos)
      << refused.status().message();
  EXPECT_FALSE(std::filesystem::exists(dir.File("db/CURRENT"))) << "an empty database was created";

  ASSERT_TRUE(testdata::WriteFile(dir.File("robots.json.migrated"), R"({"robots": []})").ok());
  refused = OpenDataDirRuntime(OptionsFor(dir));
  ASSERT_EQ(refused.status().code(), StatusCode::kFailedPrecondition);
  EXPECT_NE(refused.status().message().find("robots.json.migrated shows that it existed"), std::string::npos)
      << refused.status().message();
  EXPECT_NE(refused.status().message().find("remove robots.json.migrated and acked.ledger"), std::string::npos);

  ASSERT_TRUE(testdata::WriteFile(dir.File("robots.json"), R"({"robots": []})").ok());
  refused = OpenDataDirRuntime(OptionsFor(dir));
  ASSERT_EQ(refused.status().code(), StatusCode::kFailedPrecondition);
  EXPECT_EQ(refused.status().message(), "data_dir " + dir.path() + ": the map database " + dir.File("db") +
                                            " is missing or empty but robots.json registers robots: restore the "
                                            "database, or remove robots.json and acked.ledger to start an empty server");

  // A first start that cannot create the database (here `db` is a file).
  testdata::TempDir fresh;
  ASSERT_TRUE(testdata::WriteFile(fresh.File("db"), "not a folder").ok());
  EXPECT_FALSE(OpenDataDirRuntime(OptionsFor(fresh)).ok());
  EXPECT_FALSE(std::filesystem::exists(fresh.File("acked.ledger")));
  ASSERT_TRUE(std::filesystem::remove(fresh.File("db")));
  auto opened = OpenDataDirRuntime(OptionsFor(fresh));
  EXPECT_TRUE(opened.ok()) << opened.status().ToString();
}

// A map created without an origin has no projection until it adopts one (the first GNSS fix),
// which is stored: a restart keeps it, and a second fix does not move it.
TEST(MapRuntimeTest, AMapWithoutAnOriginAdoptsTheFirstFixAndKeepsItAcrossARestart) {
  testdata::TempDir dir;
  {
    auto runtime = OpenOrDie(dir);
    ASSERT_NE(runtime, nullptr);
    NewMap map = SimpleMap("bare");
    map.origin.reset();
    ASSERT_TRUE(runtime->CreateMap(map).ok());
    auto handle = runtime->FindMap("bare");
    ASSERT_TRUE(handle.ok());
    EXPECT_FALSE((*handle)->origin().has_value());
    EXPECT_EQ((*handle)->projection(), nullptr);
    EXPECT_FALSE(runtime->ListMaps().front().origin.has_value());
    auto bad = runtime->AdoptOrigin(**handle, {95.0, 8.0, 0.0});
    EXPECT_EQ(bad.status().code(), StatusCode::kInvalidArgument);
    EXPECT_EQ(bad.status().message().rfind("gnss.lat_deg:", 0), 0u) << bad.status().message();
    auto adopted = runtime->AdoptOrigin(**handle, {49.01, 8.42, 115.0});
    ASSERT_TRUE(adopted.ok()) << adopted.status().ToString();
    EXPECT_DOUBLE_EQ(adopted->lat_deg, 49.01);
    auto second = runtime->AdoptOrigin(**handle, {50.0, 9.0, 0.0});
    ASSERT_TRUE(second.ok());
    EXPECT_DOUBLE_EQ(second->lat_deg, 49.01);  // the first fix stays
    ASSERT_NE((*handle)->projection(), nullptr);
    EXPECT_DOUBLE_EQ(runtime->ListMaps().front().origin->lon_deg, 8.42);
    ASSERT_TRUE(runtime->Close().ok());
  }
  auto runtime = OpenOrDie(dir);
  ASSERT_NE(runtime, nullptr);
  auto handle = runtime->FindMap("bare");
  ASSERT_TRUE(handle.ok());
  ASSERT_TRUE((*handle)->origin().has_value());
  EXPECT_DOUBLE_EQ((*handle)->origin()->lat_deg, 49.01);
  EXPECT_DOUBLE_EQ((*handle)->origin()->alt_m, 115.0);
  ASSERT_NE((*handle)->projection(), nullptr);
  const localization::GeoPoint at_origin = (*handle)->projection()->ToGeodetic(Eigen::Vector3d::Zero());
  EXPECT_NEAR(at_origin.lat_deg, 49.01, 1e-12);
}

TEST(MapRuntimeTest, RayTracingIsStoredWithEachMapAndOlderRecordsTraceEveryRay) {
  testdata::TempDir dir;
  {
    auto runtime = OpenOrDie(dir);
    ASSERT_NE(runtime, nullptr);
    auto by_default = runtime->CreateMap(SimpleMap("default"));
    ASSERT_TRUE(by_default.ok()) << by_default.status().ToString();
    EXPECT_EQ(by_default->ray_tracing, mapping::RayTracing::kEndCell);  // Options' default
    NewMap exact = SimpleMap("exact");
    exact.ray_tracing = "every_ray";
    ASSERT_TRUE(runtime->CreateMap(exact).ok());
    NewMap bad = SimpleMap("bad");
    bad.ray_tracing = "bundle";
    auto refused = runtime->CreateMap(bad);
    EXPECT_EQ(refused.status().code(), StatusCode::kInvalidArgument);
    EXPECT_EQ(refused.status().message().rfind("ray_tracing:", 0), 0u) << refused.status().message();
    // A record written before the setting existed (no "ray_tracing" in its metadata).
    const storage::MapRecord older{"older", "older",
                                   R"({"origin": {"lat_deg": 49.0, "lon_deg": 8.4, "alt_m": 0.0},
                                       "voxel_size_m": 0.2, "max_range_m": 80.0, "osm_path": "",
                                       "created_timestamp_s": 1.0})"};
    ASSERT_TRUE(runtime->map_store().CreateMap(older).ok());
    ASSERT_TRUE(runtime->Close().ok());
  }
  auto runtime = OpenOrDie(dir);
  ASSERT_NE(runtime, nullptr);
  const std::pair<const char*, mapping::RayTracing> expected[] = {
      {"default", mapping::RayTracing::kEndCell},
      {"exact", mapping::RayTracing::kEveryRay},
      {"older", mapping::RayTracing::kEveryRay}};
  for (const auto& [id, tracing] : expected) {
    auto handle = runtime->FindMap(id);
    ASSERT_TRUE(handle.ok()) << id << ": " << handle.status().ToString();
    EXPECT_EQ((*handle)->info().ray_tracing, tracing) << id;
    EXPECT_EQ((*handle)->map().config().ray_tracing, tracing) << id;
  }
  EXPECT_FALSE(runtime->FindMap("bad").ok());
}

// road_layer (issue 20): the localizer of a map for sidewalk robots weighs scans against the
// footways of the real Karlsruhe OSM extract, a car's map against its vehicle roads; the choice
// is stored with the map, and maps stored before it existed use the vehicle roads.
TEST(MapRuntimeTest, RoadLayerIsStoredWithEachMapAndPicksTheLocalizersRoads) {
  testdata::TempDir dir;
  const std::string osm = testdata::DataPath("osm/OSM_2011_09_30_drive_0028_small.xml");
  {
    auto runtime = OpenOrDie(dir);
    ASSERT_NE(runtime, nullptr);
    for (const char* layer : {"", "foot", "both"}) {
      NewMap map = SimpleMap(std::string("roads_") + (*layer == '\0' ? "default" : layer));
      map.osm_path = osm;
      map.road_layer = layer;
      auto created = runtime->CreateMap(map);
      ASSERT_TRUE(created.ok()) << layer << ": " << created.status().ToString();
    }
    NewMap bad = SimpleMap("bad");
    bad.osm_path = osm;
    bad.road_layer = "sidewalk";
    auto refused = runtime->CreateMap(bad);
    EXPECT_EQ(refused.status().code(), StatusCode::kInvalidArgument);
    EXPECT_EQ(refused.status().message(), "road_layer: expected vehicle, foot or both, got \"sidewalk\"");
    NewMap no_roads = SimpleMap("no_roads");
    no_roads.road_layer = "foot";
    EXPECT_EQ(runtime->CreateMap(no_roads).status().message().rfind("road_layer: needs an osm_path", 0), 0u);
    ASSERT_TRUE(runtime->Close().ok());
  }
  auto runtime = OpenOrDie(dir);  // read back from the stored records
  ASSERT_NE(runtime, nullptr);
  const std::pair<const char*, uint8_t> expected[] = {
      {"roads_default", planning::kVehicleLayer},
      {"roads_foot", planning::kFootLayer},
      {"roads_both", planning::kVehicleLayer | planning::kFootLayer}};
  double foot_only_m = 0.0;
  for (const auto& [id, layers] : expected) {
    auto handle = runtime->FindMap(id);
    ASSERT_TRUE(handle.ok()) << id << ": " << handle.status().ToString();
    EXPECT_EQ((*handle)->info().road_layers, layers) << id;
    ASSERT_NE((*handle)->roads(), nullptr) << id;
    const auto& field = (*handle)->roads()->osm.localization_field;
    ASSERT_NE(field, nullptr) << id;
    EXPECT_EQ(field->layers(), layers) << id;
    if (layers == planning::kFootLayer) {
      // A footway away from every vehicle road: on the foot field it is a road, on the vehicle
      // field metres off one.
      for (const planning::RoadEdge& e : (*handle)->roads()->graph->edges) {
        if (e.layers != planning::kFootLayer || e.shape_map.size() < 2) continue;
        const Eigen::Vector2d mid = e.shape_map[e.shape_map.size() / 2];  // a vertex of the footway
        const double vehicle_m = static_cast<double>((*handle)->roads()->osm.vehicle_field->BilinearM(mid));
        if (vehicle_m > foot_only_m) {
          foot_only_m = vehicle_m;
          EXPECT_LT(static_cast<double>(field->BilinearM(mid)), 1.0);
        }
      }
    }
  }
  std::printf("road_layer foot: the footway vertex farthest from the vehicle roads is %.1f m from one\n", foot_only_m);
  EXPECT_GT(foot_only_m, 5.0);  // the extract has footways well away from the vehicle roads
}

// maps.memory_budget_bytes: a runtime whose budget holds a quarter of the map gives the cells of
// one that holds all of it, flush after flush and after a restart (which reads the stored blocks
// within the budget), and integrates into blocks it had evicted exactly as into resident ones.
TEST(MapRuntimeTest, AMapFourTimesTheMemoryBudgetHasTheCellsOfAnUnboundedOne) {
  const auto frames = testing::KittiFrames(6);
  ASSERT_EQ(frames.size(), 6u);
  const auto integrate = [&](MapRuntime& runtime, size_t first, size_t last) {
    for (size_t i = first; i < last; ++i) {
      const mapping::IntegrationStats st = IntegrateReported(runtime, "kitti00", testing::InputOf(frames[i]));
      EXPECT_EQ(st.blocks_unavailable, 0u);
      ASSERT_TRUE(runtime.Flush().ok());
    }
  };
  testdata::TempDir unbounded_dir, bounded_dir;
  auto unbounded = OpenOrDie(unbounded_dir);
  ASSERT_NE(unbounded, nullptr);
  ASSERT_TRUE(unbounded->CreateMap(SimpleMap("kitti00")).ok());
  integrate(*unbounded, 0, 5);
  auto reference = unbounded->FindMap("kitti00");
  ASSERT_TRUE(reference.ok());
  const mapping::MapStats full = (*reference)->map().Stats();
  ASSERT_GT(full.blocks, 1000u);

  MapRuntime::Options options = OptionsFor(bounded_dir);
  options.memory_budget_bytes = full.memory_bytes / 4;
  {
    auto runtime = OpenDataDirRuntime(options);
    ASSERT_TRUE(runtime.ok()) << runtime.status().ToString();
    ASSERT_TRUE((*runtime)->CreateMap(SimpleMap("kitti00")).ok());
    integrate(**runtime, 0, 5);
    auto handle = (*runtime)->FindMap("kitti00");
    ASSERT_TRUE(handle.ok());
    const mapping::MapStats st = (*handle)->map().Stats();
    EXPECT_GT(st.block_evictions, 0u);
    EXPECT_GT(st.block_loads, 0u);
    EXPECT_EQ(st.blocks, full.blocks);
    EXPECT_EQ(st.known_cells, full.known_cells);
    ExpectSameCells(AllCells((*handle)->map()), AllCells((*reference)->map()));
    (*handle)->map().TrimToBudget();  // what the region read loaded
    EXPECT_LE((*runtime)->memory_budget()->used_bytes(), options.memory_budget_bytes);
    ASSERT_TRUE((*runtime)->Close().ok());
  }
  // Restarted within the budget, then one more frame into both.
  auto runtime = OpenDataDirRuntime(options);
  ASSERT_TRUE(runtime.ok()) << runtime.status().ToString();
  EXPECT_LE((*runtime)->memory_budget()->used_bytes(), options.memory_budget_bytes);
  auto handle = (*runtime)->FindMap("kitti00");
  ASSERT_TRUE(handle.ok());
  EXPECT_LT((*handle)->map().Stats().resident_blocks, full.blocks);
  integrate(**runtime, 5, 6);
  integrate(*unbounded, 5, 6);
  EXPECT_EQ((*handle)->map().version(), (*reference)->map().version());
  ExpectSameCells(AllCells((*handle)->map()), AllCells((*reference)->map()));
  EXPECT_EQ((*handle)->map().BlocksChangedSince(0), (*reference)->map().BlocksChangedSince(0));
}

}  // namespace
}  // namespace mapserver

namespace mapserver {
namespace {

// Two runtimes on one store, as two cluster nodes share one (the in-memory stores stand in for
// JetStream here; server/cluster_sync.h drives these calls there): a map created by the first
// is loaded by the second as a reader, whose copy follows the writer's flushes cell by cell;
// robots registered, rotated or revoked by one are known to the other after a refresh. A writer
// with unflushed scans refuses to become a reader.
TEST(MapRuntimeTest, AReaderOnTheSameStoreFollowsTheWritersFlushesAndRobots) {
  storage::InMemoryScanLog log;
  storage::InMemoryMapStore store;
  storage::InMemoryRobotStore robots;
  MapRuntime::Options options;
  options.flush_interval_s = 0;  // flushed by hand
  const auto open = [&] {
    auto runtime = MapRuntime::Open(options, {.scan_log = log, .map_store = store, .robot_store = robots});
    EXPECT_TRUE(runtime.ok()) << runtime.status().ToString();
    return runtime.ok() ? std::move(*runtime) : nullptr;
  };
  auto reader = open();
  auto writer = open();
  ASSERT_TRUE(reader && writer);
  ASSERT_TRUE(writer->CreateMap(SimpleMap("a")).ok());
  auto loaded = reader->LoadNewMaps();
  ASSERT_TRUE(loaded.ok()) << loaded.status().ToString();
  ASSERT_EQ(loaded->size(), 1u);
  const std::shared_ptr<MapHandle> copy = (*loaded)[0];
  EXPECT_FALSE(copy->writer());
  EXPECT_TRUE((*writer->FindMap("a"))->writer());
  EXPECT_TRUE(reader->LoadNewMaps()->empty());  // loaded once

  MapHandle& original = **writer->FindMap("a");
  for (int i = 0; i < 2; ++i) {
    IntegrateReported(*writer, "a", WallScan({0.3 * i, 0, 0}, DynamicType::kStatic, DynamicType::kMovable).Input());
    // Not flushed yet: the writer may not step down, and the reader sees nothing new.
    EXPECT_EQ(writer->SetWriter(original, false).code(), StatusCode::kFailedPrecondition);
    ASSERT_TRUE(reader->RefreshFromStore(*copy).ok());
    EXPECT_EQ(copy->map().scan_count(), static_cast<uint32_t>(i));
    ASSERT_TRUE(writer->Flush().ok());
    ASSERT_TRUE(reader->RefreshFromStore(*copy).ok());
    EXPECT_EQ(copy->map().scan_count(), original.map().scan_count());
    EXPECT_EQ(copy->map().version(), original.map().version());
    ExpectSameCells(AllCells(copy->map()), AllCells(original.map()));
  }
  EXPECT_GT(AllCells(copy->map()).size(), 100u);
  EXPECT_EQ(writer->RefreshFromStore(original).code(), StatusCode::kFailedPrecondition);
  EXPECT_TRUE(writer->SetWriter(original, false).ok());  // all flushed: it may step down

  auto robot = writer->RegisterRobot("r1", "a", RegisteredRobotRole::kMapper);
  ASSERT_TRUE(robot.ok()) << robot.status().ToString();
  EXPECT_FALSE(reader->FindRobotByToken(robot->token).has_value());
  ASSERT_TRUE(reader->RefreshRobots().ok());
  ASSERT_TRUE(reader->FindRobotByToken(robot->token).has_value());
  int ended = 0;
  const uint64_t ender = reader->AddSessionEnder("a", "r1", [&] { ++ended; });
  auto rotated = writer->RotateRobotToken("a", "r1");
  ASSERT_TRUE(rotated.ok());
  ASSERT_TRUE(reader->RefreshRobots().ok());
  EXPECT_EQ(ended, 1);  // the robot's sessions on the reader end too
  EXPECT_FALSE(reader->FindRobotByToken(robot->token).has_value());
  EXPECT_TRUE(reader->FindRobotByToken(rotated->token).has_value());
  ASSERT_TRUE(reader->RefreshRobots().ok());
  EXPECT_EQ(ended, 1);  // nothing changed
  reader->RemoveSessionEnder(ender);
}

}  // namespace
}  // namespace mapserver
