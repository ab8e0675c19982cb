// The acknowledged-frames ledger (storage/ack_ledger.h) and what it is for: a real RocksDB scan
// log whose write-ahead log is damaged (bytes flipped at 20 % of it, or cut in half) opens with
// point-in-time recovery and holds fewer frames than were acknowledged; the ledger, written
// beside it, still says how many were, so the loss can be named exactly. With
// absolute_consistency the damaged database refuses to open.
#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include "storage/ack_ledger.h"
#include "storage/rocksdb_storage.h"
#include "tests/testdata/testdata.h"

namespace mapserver::storage {
namespace {

namespace fs = std::filesystem;

TEST(AckLedgerTest, RecordsSurviveReopenAndTheLastRecordOfAKeyWins) {
  testdata::TempDir dir;
  const std::string path = dir.File("acked.ledger");
  {
    auto ledger = AckLedger::Open(path);
    ASSERT_TRUE(ledger.ok()) << ledger.status().ToString();
    ASSERT_TRUE((*ledger)->Record({{"m", "r1", 5}, {"m", "r2", 9}}).ok());
    ASSERT_TRUE((*ledger)->Record({{"m", "r1", 7}, {"other", "r1", 3}}).ok());
    ASSERT_TRUE((*ledger)->Record({{"m", "r2", 4}}).ok());  // a reconciled loss goes down
  }
  auto ledger = AckLedger::Open(path);
  ASSERT_TRUE(ledger.ok());
  const auto snapshot = (*ledger)->Snapshot();
  EXPECT_EQ(snapshot.at({"m", "r1"}), 7u);
  EXPECT_EQ(snapshot.at({"m", "r2"}), 4u);
  EXPECT_EQ(snapshot.at({"other", "r1"}), 3u);
  EXPECT_EQ((*ledger)->dropped_tail_bytes(), 0u);
  ASSERT_TRUE((*ledger)->ForgetMap("m").ok());
  EXPECT_EQ((*ledger)->Snapshot().size(), 1u);
  auto reopened = AckLedger::Open(path);
  ASSERT_TRUE(reopened.ok());
  EXPECT_EQ((*reopened)->Snapshot().size(), 1u);
}

TEST(AckLedgerTest, ATornOrDamagedTailIsDroppedAndAppendsContinueAfterTheLastGoodRecord) {
  testdata::TempDir dir;
  const std::string path = dir.File("acked.ledger");
  {
    auto ledger = AckLedger::Open(path);
    ASSERT_TRUE(ledger.ok());
    ASSERT_TRUE((*ledger)->Record({{"m", "r", 1}}).ok());
    ASSERT_TRUE((*ledger)->Record({{"m", "r", 2}}).ok());
  }
  const auto size = fs::file_size(path);
  // A record cut by a crash (half of one more record) and a flipped byte in the last record.
  {
    std::ofstream out(path, std::ios::binary | std::ios::app);
    out << std::string("\x11\x00\x00\x00\x01\x02", 6);
  }
  {
    auto ledger = AckLedger::Open(path);
    ASSERT_TRUE(ledger.ok());
    EXPECT_EQ((*ledger)->Snapshot().at({"m", "r"}), 2u);
    EXPECT_EQ((*ledger)->dropped_tail_bytes(), 6u);
    ASSERT_TRUE((*ledger)->Record({{"m", "r", 3}}).ok());
  }
  {
    auto ledger = AckLedger::Open(path);
    ASSERT_TRUE(ledger.ok());
    EXPECT_EQ((*ledger)->Snapshot().at({"m", "r"}), 3u);
    EXPECT_EQ((*ledger)->dropped_tail_bytes(), 0u);
  }
  {
    std::fstream file(path, std::ios::binary | std::ios::in | std::ios::out);
    file.seekp(static_cast<std::streamoff>(size) + 10);
    file.put('\x7f');
  }
  auto ledger = AckLedger::Open(path);
  ASSERT_TRUE(ledger.ok());
  EXPECT_EQ((*ledger)->Snapshot().at({"m", "r"}), 2u);  // the damaged third record is dropped
  EXPECT_GT((*ledger)->dropped_tail_bytes(), 0u);
}

TEST(AckLedgerTest, ALargeLedgerIsCompactedToOneRecordPerKey) {
  testdata::TempDir dir;
  const std::string path = dir.File("acked.ledger");
  auto ledger = AckLedger::Open(path);
  ASSERT_TRUE(ledger.ok());
  // ~40 bytes a record: past the 4 MiB limit after ~110k records.
  std::vector<AckLedger::Entry> batch;
  for (uint64_t seq = 1; seq <= 130000; ++seq) {
    batch.push_back({"map", "robot-" + std::to_string(seq % 3), seq});
    if (batch.size() == 1000) {
      ASSERT_TRUE((*ledger)->Record(batch).ok());
      batch.clear();
    }
  }
  EXPECT_LT(fs::file_size(path), uint64_t{4} << 20);
  auto reopened = AckLedger::Open(path);
  ASSERT_TRUE(reopened.ok());
  // The last seq of each robot: 130000 % 3 == 1.
  EXPECT_EQ((*reopened)->Snapshot().at({"map", "robot-1"}), 130000u);
  EXPECT_EQ((*reopened)->Snapshot().at({"map", "robot-0"}), 129999u);
  EXPECT_EQ((*reopened)->Snapshot().at({"map", "robot-2"}), 129998u);
}

// The newest write-ahead log file of a RocksDB folder.
std::string NewestWal(const std::string& db_dir) {
  std::string newest;
  for (const auto& entry : fs::directory_iterator(db_dir)) {
    const std::string name = entry.path().string();
    if (entry.path().extension() == ".log" && name > newest) newest = name;
  }
  return newest;
}

struct Damaged {
  size_t acknowledged = 0;  // frames the log acked (and the ledger recorded)
  uint64_t ledger_seq = 0;  // what the ledger says after the damage
  uint64_t log_seq = 0;     // what the reopened log says
  size_t replayed = 0;      // records the reopened log replays
};

// Appends 40 frames of 4 kB one by one (40 synced groups), closes, damages the WAL with
// `damage`, reopens with `recovery`.
StatusOr<Damaged> AppendDamageReopen(const testdata::TempDir& dir, WalRecovery recovery,
                                     const std::function<void(const std::string& wal)>& damage) {
  RocksDbOptions options;
  options.ack_ledger_path = dir.File("acked.ledger");
  Damaged out;
  {
    auto storage = RocksDbStorage::Open(dir.File("db"), options);
    if (!storage.ok()) return storage.status();
    for (uint64_t seq = 1; seq <= 40; ++seq) {
      auto appended = AppendAndWait((*storage)->scan_log(), "m", {"robot", seq}, std::string(4000, 'a' + seq % 26));
      if (!appended.ok()) return appended.status();
      ++out.acknowledged;
    }
  }
  const std::string wal = NewestWal(dir.File("db"));
  if (wal.empty() || fs::file_size(wal) < 100000) return InternalError("no write-ahead log with the frames: " + wal);
  damage(wal);
  options.wal_recovery = recovery;
  auto storage = RocksDbStorage::Open(dir.File("db"), options);
  if (!storage.ok()) return storage.status();
  out.ledger_seq = (*storage)->ack_ledger()->Snapshot().at({"m", "robot"});
  auto last = (*storage)->scan_log().LastFor("m", "robot");
  if (!last.ok()) return last.status();
  out.log_seq = last->value_or(0);
  Status replay = (*storage)->scan_log().Replay("m", 0, [&](const LogRecord&) {
    ++out.replayed;
    return true;
  });
  if (!replay.ok()) return replay;
  return out;
}

TEST(AckLedgerTest, BytesFlippedInTheWalLoseAcknowledgedFramesThatTheLedgerStillCounts) {
  testdata::TempDir dir;
  auto damaged = AppendDamageReopen(dir, WalRecovery::kPointInTime, [](const std::string& wal) {
    std::fstream file(wal, std::ios::binary | std::ios::in | std::ios::out);
    const auto at = static_cast<std::streamoff>(fs::file_size(wal) / 5);
    file.seekp(at);
    for (int i = 0; i < 16; ++i) file.put('\xa5');
  });
  ASSERT_TRUE(damaged.ok()) << damaged.status().ToString();
  EXPECT_EQ(damaged->acknowledged, 40u);
  EXPECT_EQ(damaged->ledger_seq, 40u);
  // The log kept what precedes the damage, in order, and nothing after it.
  EXPECT_LT(damaged->log_seq, 40u);
  EXPECT_GE(damaged->log_seq, 4u);
  EXPECT_EQ(damaged->replayed, damaged->log_seq);
  std::printf("flipped WAL bytes at 20 %%: %llu of 40 acknowledged frames kept, %llu lost\n",
              static_cast<unsigned long long>(damaged->log_seq),
              static_cast<unsigned long long>(damaged->ledger_seq - damaged->log_seq));
}

TEST(AckLedgerTest, ACutWalLosesTheFramesAfterTheCutAndTheLedgerCountsThem) {
  testdata::TempDir dir;
  auto damaged = AppendDamageReopen(dir, WalRecovery::kPointInTime,
                                    [](const std::string& wal) { fs::resize_file(wal, fs::file_size(wal) / 2); });
  ASSERT_TRUE(damaged.ok()) << damaged.status().ToString();
  EXPECT_EQ(damaged->ledger_seq, 40u);
  EXPECT_LT(damaged->log_seq, 40u);
  EXPECT_GE(damaged->log_seq, 10u);
  EXPECT_EQ(damaged->replayed, damaged->log_seq);
}

TEST(AckLedgerTest, AbsoluteConsistencyRefusesADamagedWal) {
  testdata::TempDir dir;
  auto damaged = AppendDamageReopen(dir, WalRecovery::kAbsoluteConsistency, [](const std::string& wal) {
    std::fstream file(wal, std::ios::binary | std::ios::in | std::ios::out);
    file.seekp(static_cast<std::streamoff>(fs::file_size(wal) / 5));
    for (int i = 0; i < 16; ++i) file.put('\xa5');
  });
  ASSERT_FALSE(damaged.ok());
  EXPECT_EQ(damaged.status().code(), StatusCode::kDataLoss) << damaged.status().ToString();
}

}  // namespace
}  // namespace mapserver::storage
