// Crash recovery end to end: real scans are logged and integrated, dirty blocks flushed now and
// then, the process "crashes" in the middle of a flush (a batch torn by the fault-injecting store,
// storage/fault_injection.h: only its first blocks written), and the map rebuilt from the stored
// blocks plus the log equals the map built in-process from the same frames. And a
// writer killed with SIGKILL mid-stream loses no acknowledged frame and stores none twice.
#include <gtest/gtest.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <map>
#include <set>
#include <thread>

#include "storage/fault_injection.h"
#include "storage/rocksdb_storage.h"
#include "tests/storage/storage_test_util.h"

namespace mapserver::storage {
namespace {

using testing::DecodeFrame;
using testing::EncodedBlocks;
using testing::EncodeFrame;
using testing::ExpectSameCells;
using testing::LoadKittiFrames;
using testing::TestConfig;
using testing::TestFrame;

BlockPos PosOf(const mapping::BlockCoord& c) { return {c.x, c.y, c.z}; }
mapping::BlockCoord CoordOf(const BlockPos& p) { return {p.x, p.y, p.z}; }

// Integrates logged frames and flushes like the server's pipeline: it remembers which log
// position produced which scan, and the stored version of each block for the CAS.
struct Writer {
  std::unique_ptr<mapping::MultiClassMap> map;
  std::map<uint32_t, LogPosition> position_of_scan{{0, 0}};
  std::map<mapping::BlockKey, uint64_t> stored_version;

  Status Flush(MapStore& store, ScanLog& log) {
    mapping::DirtySnapshot snap = map->TakeDirtyBlocks();
    std::vector<BlockWrite> writes;
    for (mapping::DirtyBlock& b : snap.blocks) writes.push_back(WriteOf(b));
    const MapCounters counters{snap.scans, snap.version, position_of_scan.at(snap.scans)};
    MAPSERVER_RETURN_IF_ERROR(store.PutBatch("m", writes, counters));
    for (const mapping::DirtyBlock& b : snap.blocks) stored_version[mapping::PackBlockKey(b.coord)] = b.version;
    return log.Release("m", counters.applied);
  }
  BlockWrite WriteOf(mapping::DirtyBlock& b) {
    const auto it = stored_version.find(mapping::PackBlockKey(b.coord));
    return BlockWrite{PosOf(b.coord), it == stored_version.end() ? 0 : it->second, b.version,
                      position_of_scan.at(b.last_scan), std::move(b.encoded)};
  }
};

TEST(RecoveryTest, RestoredBlocksPlusReplayedLogEqualTheReferenceMap) {
  constexpr size_t kTornBlocks = 40;  // of a few hundred dirty blocks
  const std::vector<TestFrame> frames = LoadKittiFrames(14, 21);
  ASSERT_EQ(frames.size(), 14u);
  testdata::TempDir dir;
  {
    auto db = RocksDbStorage::Open(dir.File("db"));
    ASSERT_TRUE(db.ok()) << db.status().ToString();
    ASSERT_TRUE((*db)->map_store().CreateMap({"m", "test map", ""}).ok());
    Writer w;
    w.map = std::move(*mapping::MultiClassMap::Create(TestConfig()));
    for (size_t i = 0; i < frames.size(); ++i) {
      StatusOr<AppendResult> a = AppendAndWait((*db)->scan_log(), "m", {"robot", i + 1}, EncodeFrame(frames[i]));
      ASSERT_TRUE(a.ok()) << a.status().ToString();
      const mapping::IntegrationStats s = w.map->Integrate(frames[i].Input());
      w.position_of_scan[s.scan] = a->position;
      if (i % 4 == 3) {  // after scans 4, 8, 12
        ASSERT_TRUE(w.Flush((*db)->map_store(), (*db)->scan_log()).ok());
      }
    }
    // The last flush is torn: its first kTornBlocks blocks are written, the counters are not,
    // and the store acts as crashed; then the map and the storage objects go away.
    FaultSwitches faults;
    FaultInjectionMapStore torn((*db)->map_store(), faults);
    FaultInjectionScanLog torn_log((*db)->scan_log(), faults);
    faults.TearNextBatch(kTornBlocks);
    const Status flushed = w.Flush(torn, torn_log);
    EXPECT_EQ(flushed.message(), "injected crash");
    ASSERT_TRUE(faults.crashed());
    size_t newer = 0;
    ASSERT_TRUE((*db)->map_store().Changes("m", (*db)->map_store().GetCounters("m")->version, [&](const StoredBlock&) {
      return ++newer, true;
    }).ok());
    EXPECT_EQ(newer, kTornBlocks) << "blocks newer than the counters";
  }

  auto db = RocksDbStorage::Open(dir.File("db"));
  ASSERT_TRUE(db.ok()) << db.status().ToString();
  auto recovered = std::move(*mapping::MultiClassMap::Create(TestConfig()));
  StatusOr<MapCounters> counters = (*db)->map_store().GetCounters("m");
  ASSERT_TRUE(counters.ok());
  EXPECT_EQ(counters->scans, 12u);
  Status restored = (*db)->map_store().ScanRegion(
      "m", {{-kBlockPosLimit, -kBlockPosLimit, -kBlockPosLimit}, {kBlockPosLimit - 1, kBlockPosLimit - 1, kBlockPosLimit - 1}},
      [&](const StoredBlock& b) {
        EXPECT_TRUE(recovered->RestoreBlock(CoordOf(b.pos), b.bytes).ok());
        return true;
      });
  ASSERT_TRUE(restored.ok()) << restored.ToString();
  recovered->RestoreCounters(counters->scans, counters->version);
  size_t replayed = 0;
  ASSERT_TRUE((*db)->scan_log().Replay("m", counters->applied + 1, [&](const LogRecord& r) {
    TestFrame f;
    EXPECT_TRUE(DecodeFrame(r.bytes, f));
    recovered->Integrate(f.Input());
    ++replayed;
    return true;
  }).ok());
  EXPECT_EQ(replayed, 2u);  // scans 13, 14: the log before the last whole flush was released

  auto reference = std::move(*mapping::MultiClassMap::Create(TestConfig()));
  for (const TestFrame& f : frames) reference->Integrate(f.Input());
  EXPECT_EQ(recovered->scan_count(), reference->scan_count());
  EXPECT_EQ(recovered->version(), reference->version());
  EXPECT_EQ(EncodedBlocks(*recovered), EncodedBlocks(*reference));
  EXPECT_GT(ExpectSameCells(*reference, *recovered), 100000u);
}

// The child appends frames from 4 threads and reports each acknowledged seq through a pipe; the
// parent kills it with SIGKILL after a while. Every acknowledged frame must be in the log exactly
// once, positions dense from 1.
TEST(RecoveryTest, WriterKilledMidStreamKeepsEveryAcknowledgedFrameOnce) {
  testdata::TempDir dir;
  const std::string path = dir.File("db");
  int fds[2];
  ASSERT_EQ(pipe(fds), 0);
  const pid_t child = fork();
  ASSERT_GE(child, 0);
  if (child == 0) {
    close(fds[0]);
    auto db = RocksDbStorage::Open(path);
    if (!db.ok()) _exit(2);
    std::vector<std::thread> threads;
    for (uint64_t t = 0; t < 4; ++t) {
      threads.emplace_back([&, t] {
        for (uint64_t seq = 1;; ++seq) {
          StatusOr<AppendResult> r = AppendAndWait((*db)->scan_log(), "m", {"robot" + std::to_string(t), seq},
                                                   std::string(2000, static_cast<char>('a' + t)));
          if (!r.ok()) _exit(3);
          const uint64_t msg[2] = {t, seq};
          if (write(fds[1], msg, sizeof(msg)) != sizeof(msg)) _exit(4);
        }
      });
    }
    for (auto& th : threads) th.join();
    _exit(0);
  }
  close(fds[1]);
  std::map<uint64_t, uint64_t> acked;  // robot -> highest acknowledged seq
  size_t total = 0;
  uint64_t msg[2];
  while (total < 1500 && read(fds[0], msg, sizeof(msg)) == sizeof(msg)) {
    acked[msg[0]] = std::max(acked[msg[0]], msg[1]);
    ++total;
  }
  kill(child, SIGKILL);
  int status = 0;
  waitpid(child, &status, 0);
  close(fds[0]);
  ASSERT_TRUE(WIFSIGNALED(status)) << "child exited with " << WEXITSTATUS(status);
  ASSERT_EQ(total, 1500u);

  auto db = RocksDbStorage::Open(path);
  ASSERT_TRUE(db.ok()) << db.status().ToString();
  std::map<std::string, std::set<uint64_t>> stored;
  LogPosition expected_position = 1;
  ASSERT_TRUE((*db)->scan_log().Replay("m", 0, [&](const LogRecord& r) {
    EXPECT_EQ(r.position, expected_position++);
    EXPECT_TRUE(stored[r.frame.robot_id].insert(r.frame.seq).second) << "twice: " << r.frame.robot_id << "#" << r.frame.seq;
    EXPECT_EQ(r.bytes.size(), 2000u);
    return true;
  }).ok());
  for (const auto& [robot, last] : acked) {
    const std::string id = "robot" + std::to_string(robot);
    for (uint64_t seq = 1; seq <= last; ++seq) ASSERT_TRUE(stored[id].count(seq)) << id << "#" << seq << " acknowledged but lost";
    EXPECT_GE((*db)->scan_log().LastFor("m", id)->value_or(0), last);
  }
}

}  // namespace
}  // namespace mapserver::storage
