#include "storage/jetstream_map_store.h"

#include <unistd.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <condition_variable>
#include <cstdio>
#include <map>
#include <mutex>
#include <random>
#include <set>
#include <thread>
#include <unordered_map>

#include "storage/jetstream_common.h"
#include "storage/keys.h"

// GCC 12 reports a false -Wrestrict inside std::operator+(const char*, std::string&&) when
// inlined (GCC bug 105329); the error messages here are built that way.
#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC diagnostic ignored "-Wrestrict"
#endif

namespace mapserver::storage {
namespace {

using jetstream::Hex;
using jetstream::KvValue;
using jetstream::KvWriteIf;

constexpr char kMapsBucket[] = "MAPSTORE_MAPS";
constexpr char kRobotsBucket[] = "MAPSTORE_ROBOTS";
constexpr char kRobotsKey[] = "all";
constexpr char kLeasesBucket[] = "MAPSTORE_LEASES";
constexpr char kCountersKey[] = "n";
constexpr char kBlockKeyPrefix[] = "b.";
// Compare-and-set tries of a record that many nodes write (a map's record, the registered
// robots) before giving up as ABORTED.
constexpr int kCasTries = 20;
// Checkpoints (a robot's estimator history: megabytes) are stored in parts of this size, below
// the server's max_payload (1 MB by default).
constexpr size_t kCheckpointPartBytes = size_t{512} << 10;

// Length-prefixed fields of a value.
void PutBytes(std::string& out, std::string_view bytes) {
  AppendBigEndian64(out, bytes.size());
  out.append(bytes);
}

class Reader {
 public:
  explicit Reader(std::string_view in) : in_(in) {}
  bool U64(uint64_t* v) {
    const std::optional<uint64_t> r = ReadBigEndian64(in_, at_);
    if (!r) return false;
    *v = *r;
    at_ += 8;
    return true;
  }
  bool Bytes(std::string* out) {
    uint64_t n = 0;
    if (!U64(&n) || n > in_.size() - at_) return false;
    out->assign(in_.substr(at_, n));
    at_ += n;
    return true;
  }
  std::string_view Rest() const { return in_.substr(at_); }
  bool AtEnd() const { return at_ == in_.size(); }

 private:
  std::string_view in_;
  size_t at_ = 0;
};

std::string EncodeRecord(const MapRecord& r) {
  std::string out;
  PutBytes(out, r.id);
  PutBytes(out, r.name);
  PutBytes(out, r.metadata);
  return out;
}

std::optional<MapRecord> DecodeRecord(std::string_view bytes) {
  Reader in(bytes);
  MapRecord r;
  if (!in.Bytes(&r.id) || !in.Bytes(&r.name) || !in.Bytes(&r.metadata) || !in.AtEnd()) return std::nullopt;
  return r;
}

std::string BlockKey(const BlockPos& pos) {
  char text[24];
  std::snprintf(text, sizeof(text), "b.%016llx", static_cast<unsigned long long>(MortonOf(pos)));
  return text;
}

std::optional<uint64_t> MortonOfKey(std::string_view key) {
  if (key.size() != 18 || key.substr(0, 2) != kBlockKeyPrefix) return std::nullopt;
  uint64_t code = 0;
  for (const char c : key.substr(2)) {
    const int d = c >= '0' && c <= '9' ? c - '0' : (c >= 'a' && c <= 'f' ? c - 'a' + 10 : -1);
    if (d < 0) return std::nullopt;
    code = code * 16 + static_cast<uint64_t>(d);
  }
  return code;
}

// A block's value: its version, applied position, the lease epoch of the node that wrote it
// (the fencing token), then its bytes.
std::string EncodeBlock(const BlockWrite& w, uint64_t epoch) {
  std::string out;
  AppendBigEndian64(out, w.version);
  AppendBigEndian64(out, w.applied);
  AppendBigEndian64(out, epoch);
  out.append(w.bytes);
  return out;
}

std::optional<StoredBlock> DecodeBlock(const BlockPos& pos, std::string_view bytes, uint64_t* epoch) {
  Reader in(bytes);
  StoredBlock b;
  b.pos = pos;
  uint64_t written_in = 0;
  if (!in.U64(&b.version) || !in.U64(&b.applied) || !in.U64(&written_in)) return std::nullopt;
  if (epoch != nullptr) *epoch = written_in;
  b.bytes = std::string(in.Rest());
  return b;
}

// The map's `n` value: counters, the checkpoint generation, and the generation of each robot's
// current checkpoint.
struct CountersValue {
  MapCounters counters;
  uint64_t epoch = 0;  // lease epoch of the writer (fencing token)
  uint64_t generation = 0;
  struct Stored {
    uint64_t generation = 0;
    uint64_t parts = 0;
  };
  std::map<std::string, Stored> checkpoints;  // robot id -> where its checkpoint is

  std::string Encode() const {
    std::string out;
    AppendBigEndian64(out, counters.scans);
    AppendBigEndian64(out, counters.version);
    AppendBigEndian64(out, counters.applied);
    AppendBigEndian64(out, epoch);
    AppendBigEndian64(out, generation);
    AppendBigEndian64(out, checkpoints.size());
    for (const auto& [robot, where] : checkpoints) {
      PutBytes(out, robot);
      AppendBigEndian64(out, where.generation);
      AppendBigEndian64(out, where.parts);
    }
    return out;
  }
  static std::optional<CountersValue> Decode(std::string_view bytes) {
    Reader in(bytes);
    CountersValue v;
    uint64_t scans = 0, robots = 0;
    if (!in.U64(&scans) || !in.U64(&v.counters.version) || !in.U64(&v.counters.applied) || !in.U64(&v.epoch) ||
        !in.U64(&v.generation) ||
        !in.U64(&robots)) {
      return std::nullopt;
    }
    v.counters.scans = static_cast<uint32_t>(scans);
    for (uint64_t i = 0; i < robots; ++i) {
      std::string robot;
      Stored where;
      if (!in.Bytes(&robot) || !in.U64(&where.generation) || !in.U64(&where.parts)) return std::nullopt;
      v.checkpoints[robot] = where;
    }
    if (!in.AtEnd()) return std::nullopt;
    return v;
  }
};

std::string CheckpointKey(std::string_view robot_id, uint64_t generation, uint64_t part) {
  return "c." + Hex(robot_id) + "." + std::to_string(generation) + "." + std::to_string(part);
}

Status Unreadable(std::string_view map_id, std::string_view what) {
  return DataLossError("jetstream map store: " + std::string(what) + " of map '" + std::string(map_id) + "' is unreadable");
}

// Before another compare-and-set try: a wait that grows with the try and is drawn at random, so
// that writers who collided do not collide again in step (two nodes registering robots at once).
void WaitBeforeCasTry(int attempt) {
  if (attempt == 0) return;
  thread_local std::minstd_rand random(std::random_device{}());
  const int most_ms = std::min(1 << std::min(attempt, 8), 200);
  std::this_thread::sleep_for(std::chrono::milliseconds(std::uniform_int_distribution<int>(0, most_ms)(random)));
}

}  // namespace

struct JetStreamMapStore::Impl {
  std::unique_ptr<jetstream::Connection> connection;
  kvStore* maps = nullptr;
  std::mutex mutex;
  std::map<std::string, kvStore*, std::less<>> buckets;                          // guarded by mutex
  std::map<std::string, std::shared_ptr<std::mutex>, std::less<>> write_locks;  // guarded by mutex
  // The blocks this node wrote last, by map and Morton code: a writer that holds the lease is
  // the only one, so what it wrote under its current epoch is what is stored, and its next
  // write of the block needs no read (one request instead of two, and no read that a lagging
  // replica could answer with an old revision). Another writer in between makes the write's
  // compare-and-set fail; the entry is then dropped and the block read.
  struct Written {
    uint64_t revision = 0;
    uint64_t version = 0;
    uint64_t epoch = 0;
  };
  // The outer map guarded by mutex; a map's entries by the map's write lock.
  std::map<std::string, std::unordered_map<uint64_t, Written>, std::less<>> written_blocks;
  // Per map, the KV revision of the counters value at which GetCounters first read each recent
  // counters version. Every block a flush writes goes in before the flush's counters, so the
  // blocks of any later version are at revisions after it: Changes since such a version reads
  // only the bucket's messages after that revision instead of every block of the map.
  static constexpr size_t kCountersRemembered = 32;
  std::map<std::string, std::map<uint64_t, uint64_t>, std::less<>> counters_seen;  // guarded by mutex

  // The highest revision of the counters this node read, per map: a stream whose leader answers
  // with a last sequence below it lags (or recovers) behind what this node already saw.
  // With the creation time of the bucket's stream they were read on: a stream made again (the
  // map deleted and created again by another node) starts its revisions anew.
  std::map<std::string, uint64_t, std::less<>> counters_read_at;  // guarded by mutex
  std::map<std::string, int64_t, std::less<>> stream_created;    // guarded by mutex
  Status CheckNotBehindCounters(std::string_view map_id, uint64_t last_seq, int64_t created,
                                bool* made_again = nullptr) {
    std::lock_guard lock(mutex);
    if (made_again != nullptr) *made_again = false;
    auto made = stream_created.find(map_id);
    if (made == stream_created.end()) {
      stream_created.emplace(std::string(map_id), created);
    } else if (made->second != created) {
      made->second = created;
      if (auto seen = counters_seen.find(map_id); seen != counters_seen.end()) counters_seen.erase(seen);
      if (auto read = counters_read_at.find(map_id); read != counters_read_at.end()) counters_read_at.erase(read);
      if (made_again != nullptr) *made_again = true;
      return Status::Ok();
    }
    auto it = counters_read_at.find(map_id);
    if (it == counters_read_at.end() || last_seq >= it->second) return Status::Ok();
    return UnavailableError("map '" + std::string(map_id) + "': its bucket answered up to revision " +
                            std::to_string(last_seq) + ", behind the counters read at revision " +
                            std::to_string(it->second) + " (a server that lags or recovers); read again later");
  }

  void RememberCounters(std::string_view map_id, uint64_t version, uint64_t revision) {
    std::lock_guard lock(mutex);
    uint64_t& read_at = counters_read_at[std::string(map_id)];
    read_at = std::max(read_at, revision);
    auto it = counters_seen.find(map_id);
    if (it == counters_seen.end()) it = counters_seen.emplace(std::string(map_id), std::map<uint64_t, uint64_t>{}).first;
    it->second.emplace(version, revision);  // the first revision: reading from it misses nothing
    while (it->second.size() > kCountersRemembered) it->second.erase(it->second.begin());
  }
  std::optional<uint64_t> CountersRevisionAt(std::string_view map_id, uint64_t version) {
    std::lock_guard lock(mutex);
    auto it = counters_seen.find(map_id);
    if (it == counters_seen.end()) return std::nullopt;
    auto at = it->second.find(version);
    if (at == it->second.end()) return std::nullopt;
    return at->second;
  }
  void ForgetCounters(std::string_view map_id) {
    std::lock_guard lock(mutex);
    if (auto it = counters_seen.find(map_id); it != counters_seen.end()) counters_seen.erase(it);
    if (auto it = counters_read_at.find(map_id); it != counters_read_at.end()) counters_read_at.erase(it);
    if (auto it = stream_created.find(map_id); it != stream_created.end()) stream_created.erase(it);
  }

  ~Impl() {
    StopRenewingAndRelease();
    for (auto& [id, kv] : buckets) kvStore_Destroy(kv);
    kvStore_Destroy(maps);
    kvStore_Destroy(leases_kv);
  }

  static std::string BucketOf(std::string_view map_id) { return "MAPSTORE_" + jetstream::NameHashOf(map_id); }

  std::shared_ptr<std::mutex> WriteLock(std::string_view map_id) {
    std::lock_guard lock(mutex);
    auto it = write_locks.find(map_id);
    if (it == write_locks.end()) it = write_locks.emplace(std::string(map_id), std::make_shared<std::mutex>()).first;
    return it->second;
  }

  // --- Single-writer leases: one key per map in a bucket whose entries expire lease_ttl_s after
  // their last write. A node takes a map's lease at its first write (Create: only if nobody
  // holds it), renews it every third of the TTL (Update on the revision it last wrote), and
  // writes the lease's epoch (the revision it was taken at: it only grows) into every block and
  // the counters. A write whose block or counters carry a newer epoch is refused, so a node that
  // was paused past its lease cannot overwrite what the new owner wrote.
  struct Lease {
    uint64_t epoch = 0;
    uint64_t revision = 0;
    std::chrono::steady_clock::time_point renewed;
    bool lost = false;
    bool lost_answered = false;  // a claim answered it as lost (Claim)
  };
  kvStore* leases_kv = nullptr;
  std::string node_id;
  std::map<std::string, Lease, std::less<>> leases;  // guarded by mutex
  std::condition_variable renew_wake;
  bool stopping = false;        // guarded by mutex
  bool renewal_paused = false;  // guarded by mutex (tests)
  std::thread renewer;

  double lease_ttl_s() const { return connection->options().lease_ttl_s; }

  StatusOr<uint64_t> HoldLease(std::string_view map_id) {
    std::lock_guard lock(mutex);
    return HoldLeaseLocked(map_id);
  }

  // A lost lease is first answered as lost (a reader's claim) while the node's writes stay
  // refused, so that the node stops writing the map (a flush under way included) before any
  // claim may take it again; the next claim forgets it and takes the lease again if free (the
  // caller reloads the map then). Taking it back at once let a writer paused past its lease
  // finish a flush of its old copy under the new epoch.
  StatusOr<WriterClaim> Claim(std::string_view map_id) {
    std::lock_guard lock(mutex);
    auto it = leases.find(map_id);
    bool answer_lost = false;
    if (it != leases.end() && it->second.lost) {
      answer_lost = !it->second.lost_answered;
      if (answer_lost) {
        it->second.lost_answered = true;
      } else {
        leases.erase(it);
      }
    }
    if (!answer_lost) {
      StatusOr<uint64_t> epoch = HoldLeaseLocked(map_id);
      if (epoch.ok()) return WriterClaim{true, node_id, *epoch};
      if (epoch.status().code() != StatusCode::kFailedPrecondition) return epoch.status();
    }
    StatusOr<std::optional<KvValue>> holder = connection->KvGet(leases_kv, Hex(map_id));
    if (!holder.ok()) return holder.status();
    return WriterClaim{false, holder->has_value() ? (*holder)->bytes : std::string(), 0};
  }

  StatusOr<uint64_t> HoldLeaseLocked(std::string_view map_id) {
    auto it = leases.find(map_id);
    if (it != leases.end()) {
      if (it->second.lost) {
        return FailedPreconditionError("map '" + std::string(map_id) + "': node '" + node_id +
                                       "' lost its write lease (not renewed within " + std::to_string(lease_ttl_s()) +
                                       " s, or taken by another node); it writes nothing more to this map");
      }
      return it->second.epoch;
    }
    StatusOr<uint64_t> taken = KvWriteIf(leases_kv, Hex(map_id), node_id, 0);
    if (taken.status().code() == StatusCode::kAborted) {
      StatusOr<std::optional<KvValue>> holder = connection->KvGet(leases_kv, Hex(map_id));
      const std::string who = holder.ok() && holder->has_value() ? (*holder)->bytes : std::string("another node");
      return FailedPreconditionError("map '" + std::string(map_id) + "' is written by node '" + who +
                                     "' (it holds the map's write lease); node '" + node_id + "' may not write it");
    }
    if (!taken.ok()) return taken.status();
    leases[std::string(map_id)] = Lease{*taken, *taken, std::chrono::steady_clock::now(), false, false};
    return *taken;
  }

  void RenewLoop() {
    const auto period = std::chrono::duration<double>(lease_ttl_s() / 3.0);
    std::unique_lock lock(mutex);
    while (!stopping) {
      renew_wake.wait_for(lock, period, [this] { return stopping; });
      if (stopping || renewal_paused) continue;
      for (auto& [map_id, lease] : leases) {
        if (lease.lost) continue;
        const std::string key = Hex(map_id);
        const uint64_t revision = lease.revision;
        lock.unlock();
        StatusOr<uint64_t> renewed = KvWriteIf(leases_kv, key, node_id, revision);
        lock.lock();
        const auto now = std::chrono::steady_clock::now();
        if (renewed.ok()) {
          lease.revision = *renewed;
          lease.renewed = now;
        } else if (renewed.status().code() == StatusCode::kAborted ||
                   std::chrono::duration<double>(now - lease.renewed).count() >= lease_ttl_s()) {
          lease.lost = true;  // another node took it, or it expired while JetStream was unreachable
        }
      }
    }
  }

  void StopRenewingAndRelease() {
    {
      std::lock_guard lock(mutex);
      stopping = true;
    }
    renew_wake.notify_all();
    if (renewer.joinable()) renewer.join();
    for (const auto& [map_id, lease] : leases) {
      if (!lease.lost) kvStore_Delete(leases_kv, Hex(map_id).c_str());  // best effort: else it expires
    }
  }

  static Status CheckEpoch(std::string_view map_id, const std::string& what, uint64_t stored, uint64_t mine) {
    if (stored <= mine) return Status::Ok();
    return FailedPreconditionError("map '" + std::string(map_id) + "': " + what + " was written by a newer owner (lease epoch " +
                                   std::to_string(stored) + ", this node's " + std::to_string(mine) + ")");
  }

  StatusOr<std::optional<KvValue>> RecordOf(std::string_view map_id) {
    MAPSERVER_RETURN_IF_ERROR(ValidateId("map_id", map_id));
    return connection->KvGet(maps, Hex(map_id));
  }

  // The bucket of an existing map; NOT_FOUND for an unknown one.
  StatusOr<kvStore*> MapBucket(std::string_view map_id) {
    StatusOr<std::optional<KvValue>> record = RecordOf(map_id);
    if (!record.ok()) return record.status();
    if (!record->has_value()) return NotFoundError("map '" + std::string(map_id) + "' not found");
    std::lock_guard lock(mutex);
    if (auto it = buckets.find(map_id); it != buckets.end()) return it->second;
    StatusOr<kvStore*> kv = connection->OpenBucket(BucketOf(map_id), "mapserver map store of map " + Hex(map_id));
    if (!kv.ok()) return kv.status();
    buckets.emplace(std::string(map_id), *kv);
    return *kv;
  }

  void ForgetBucket(std::string_view map_id) {
    std::lock_guard lock(mutex);
    if (auto it = buckets.find(map_id); it != buckets.end()) {
      kvStore_Destroy(it->second);
      buckets.erase(it);
    }
  }

  StatusOr<CountersValue> CountersOf(kvStore* kv, std::string_view map_id, uint64_t* revision) {
    StatusOr<std::optional<KvValue>> value = connection->KvGet(kv, kCountersKey);
    if (!value.ok()) return value.status();
    if (revision != nullptr) *revision = value->has_value() ? (*value)->revision : 0;
    if (!value->has_value()) return CountersValue{};
    std::optional<CountersValue> decoded = CountersValue::Decode((*value)->bytes);
    if (!decoded) return Unreadable(map_id, "the counters");
    return *decoded;
  }

  StatusOr<std::optional<StoredBlock>> BlockAt(kvStore* kv, std::string_view map_id, const BlockPos& pos,
                                               uint64_t* revision, uint64_t* epoch = nullptr) {
    StatusOr<std::optional<KvValue>> value = connection->KvGet(kv, BlockKey(pos));
    if (!value.ok()) return value.status();
    if (revision != nullptr) *revision = value->has_value() ? (*value)->revision : 0;
    if (epoch != nullptr) *epoch = 0;
    if (!value->has_value()) return std::optional<StoredBlock>{};
    std::optional<StoredBlock> block = DecodeBlock(pos, (*value)->bytes, epoch);
    if (!block) return Unreadable(map_id, "block " + ToString(pos));
    return block;
  }

  // Checks every write against the stored block (and the batch against itself); the revisions
  // the checks read, in `revisions`.
  std::unordered_map<uint64_t, Written>& WrittenOf(std::string_view map_id) {
    std::lock_guard lock(mutex);
    auto it = written_blocks.find(map_id);
    if (it == written_blocks.end()) {
      it = written_blocks.emplace(std::string(map_id), std::unordered_map<uint64_t, Written>{}).first;
    }
    return it->second;
  }

  // The block as the bucket stream's leader has it (never a lagging replica, which a KV get may
  // ask), with its revision and the epoch it was written in.
  StatusOr<std::optional<StoredBlock>> BlockAtLeader(std::string_view map_id, const BlockPos& pos, uint64_t* revision,
                                                     uint64_t* epoch) {
    const std::string stream = "KV_" + BucketOf(map_id);
    const std::string subject = "$KV." + BucketOf(map_id) + "." + BlockKey(pos);
    jsOptions o = connection->RequestOptions();
    jsErrCode jerr = static_cast<jsErrCode>(0);
    natsMsg* msg = nullptr;
    const natsStatus s = js_GetLastMsg(&msg, connection->js(), stream.c_str(), subject.c_str(), &o, &jerr);
    *revision = 0;
    *epoch = 0;
    if (jerr == JSNoMessageFoundErr) return std::optional<StoredBlock>{};  // the leader holds none
    if (s != NATS_OK) return jetstream::NatsError("read of " + subject, s == NATS_NOT_FOUND ? NATS_ERR : s, jerr);
    const char* operation = nullptr;
    const bool removed = natsMsgHeader_Get(msg, "KV-Operation", &operation) == NATS_OK;
    std::optional<StoredBlock> block;
    if (!removed) {
      block = DecodeBlock(pos, std::string_view(natsMsg_GetData(msg), static_cast<size_t>(natsMsg_GetDataLength(msg))),
                          epoch);
    }
    *revision = natsMsg_GetSequence(msg);
    natsMsg_Destroy(msg);
    if (removed) return std::optional<StoredBlock>{};
    if (!block) return Unreadable(map_id, "block " + ToString(pos));
    return block;
  }

  // The rules of one block write against the stored block; its KV revision for the write. With
  // `from_leader` the block is read from the stream's leader (after a compare-and-set failed).
  StatusOr<uint64_t> CheckWrite(kvStore* kv, std::string_view map_id, const BlockWrite& w, uint64_t epoch,
                                bool from_leader = false) {
    const std::unordered_map<uint64_t, Written>& known = WrittenOf(map_id);
    if (auto it = known.find(MortonOf(w.pos)); it != known.end() && it->second.epoch == epoch) {
      MAPSERVER_RETURN_IF_ERROR(CheckBlockWrite(map_id, w, it->second.version));
      return it->second.revision;
    }
    uint64_t revision = 0, written_in = 0;
    StatusOr<std::optional<StoredBlock>> stored = from_leader ? BlockAtLeader(map_id, w.pos, &revision, &written_in)
                                                              : BlockAt(kv, map_id, w.pos, &revision, &written_in);
    if (!stored.ok()) return stored.status();
    MAPSERVER_RETURN_IF_ERROR(CheckEpoch(map_id, "block " + ToString(w.pos), written_in, epoch));
    const std::optional<uint64_t> version =
        stored->has_value() ? std::optional<uint64_t>{(*stored)->version} : std::nullopt;
    MAPSERVER_RETURN_IF_ERROR(CheckBlockWrite(map_id, w, version));
    return revision;
  }

  // Whether this node wrote the block last under `epoch` (its write needs no read).
  bool Known(std::string_view map_id, const BlockWrite& w, uint64_t epoch) {
    const std::unordered_map<uint64_t, Written>& known = WrittenOf(map_id);
    auto it = known.find(MortonOf(w.pos));
    return it != known.end() && it->second.epoch == epoch;
  }

  // With `optimistic_creates`, a block this node has not written (and whose write expects no
  // version) is not read: it is written as a create (revision 0 in `revisions`).
  Status CheckWrites(kvStore* kv, std::string_view map_id, std::span<const BlockWrite> writes, uint64_t epoch,
                     std::vector<uint64_t>* revisions, bool optimistic_creates = false) {
    std::set<uint64_t> seen;
    for (const BlockWrite& w : writes) {
      MAPSERVER_RETURN_IF_ERROR(ValidateBlockPos(w.pos));
      if (!seen.insert(MortonOf(w.pos)).second) {
        return InvalidArgumentError("map '" + std::string(map_id) + "': block " + ToString(w.pos) + " listed twice in one batch");
      }
      if (optimistic_creates && !w.expected_version && !Known(map_id, w, epoch)) {
        // Not written by this node under its lease: most such blocks are new (the robots reach
        // new ground), so the write goes out as a create rather than after a read each. Where
        // the block exists the create fails, and WriteBlocks checks it on a fresh read then.
        revisions->push_back(0);
        continue;
      }
      StatusOr<uint64_t> revision = CheckWrite(kv, map_id, w, epoch);
      if (!revision.ok()) return revision.status();
      revisions->push_back(*revision);
    }
    return Status::Ok();
  }

  // A KV read of a replicated bucket may be answered by a replica that lags (direct get), so a
  // compare-and-set on the revision it gave can fail although nobody else wrote: the write is
  // checked again on a fresh read (the epoch and version rules included) and retried a few times.
  static constexpr int kStaleReadRetries = 5;

  // The writes, compare-and-set on `revisions`, published all at once (Connection::KvWriteAll:
  // a flush of thousands of blocks costs a few round trips, not one each). The writes whose
  // compare-and-set failed (an optimistic create of a block that exists, or a stale read) are
  // checked again on a read of their block from the stream's leader and sent again together, a
  // few rounds at most.
  Status WriteBlocks(kvStore* kv, std::string_view map_id, std::span<const BlockWrite> writes, uint64_t epoch,
                     const std::vector<uint64_t>& revisions) {
    std::unordered_map<uint64_t, Written>& known = WrittenOf(map_id);
    std::vector<size_t> round(writes.size());
    for (size_t i = 0; i < writes.size(); ++i) round[i] = i;
    std::vector<uint64_t> revision = revisions;
    for (int attempt = 0;; ++attempt) {
      std::vector<jetstream::Connection::KvWrite> batch;
      batch.reserve(round.size());
      for (const size_t i : round) batch.push_back({BlockKey(writes[i].pos), EncodeBlock(writes[i], epoch), revision[i]});
      const jetstream::Connection::KvWriteResults results = connection->KvWriteAll(BucketOf(map_id), batch);
      std::vector<size_t> again;
      Status error = Status::Ok();
      for (size_t k = 0; k < round.size(); ++k) {
        const size_t i = round[k];
        const uint64_t code = MortonOf(writes[i].pos);
        if (results[k].ok()) {
          known[code] = Written{*results[k], writes[i].version, epoch};
          continue;
        }
        known.erase(code);  // unknown now: read again
        if (results[k].status().code() == StatusCode::kAborted && attempt < kStaleReadRetries) {
          again.push_back(i);
        } else if (error.ok()) {
          error = results[k].status();
        }
      }
      if (!error.ok()) return error;
      if (again.empty()) return Status::Ok();
      // A failed create found the block stored: no wait. Another failure (a write of the block
      // between our read and our write): a short one before reading again.
      if (attempt > 0) std::this_thread::sleep_for(std::chrono::milliseconds(10 * attempt));
      for (const size_t i : again) {
        StatusOr<uint64_t> fresh = CheckWrite(kv, map_id, writes[i], epoch, /*from_leader=*/true);
        if (!fresh.ok()) return fresh.status();
        revision[i] = *fresh;
      }
      round = std::move(again);
    }
  }

  // The stored blocks whose key passes `want`, read one by one.
  StatusOr<std::vector<StoredBlock>> BlocksWhere(kvStore* kv, std::string_view map_id,
                                                 const std::function<bool(const BlockPos&)>& want) {
    uint64_t last_seq = 0;
    int64_t created = 0;
    StatusOr<std::vector<std::string>> keys = connection->KvKeysAtLeader(kv, &last_seq, &created);
    if (!keys.ok()) return keys.status();
    MAPSERVER_RETURN_IF_ERROR(CheckNotBehindCounters(map_id, last_seq, created));
    std::vector<uint64_t> codes;
    for (const std::string& key : *keys) {
      const std::optional<uint64_t> code = MortonOfKey(key);
      if (code && want(PosOfMorton(*code))) codes.push_back(*code);
    }
    std::sort(codes.begin(), codes.end());
    // One get per block, from the stream's leader: several requests in flight at once (the
    // connection is shared by the threads), since each waits a round trip.
    std::vector<std::optional<StoredBlock>> found(codes.size());
    std::mutex error_mutex;
    Status error = Status::Ok();
    std::atomic<size_t> next{0};
    const auto read = [&] {
      for (size_t i = next++; i < codes.size(); i = next++) {
        {
          std::lock_guard lock(error_mutex);
          if (!error.ok()) return;
        }
        StatusOr<std::optional<StoredBlock>> block = ListedBlock(kv, map_id, PosOfMorton(codes[i]));
        if (!block.ok()) {
          std::lock_guard lock(error_mutex);
          if (error.ok()) error = block.status();
          return;
        }
        found[i] = std::move(*block);
      }
    };
    const size_t threads = std::min<size_t>(kParallelReads, (codes.size() + 63) / 64);
    std::vector<std::thread> readers;
    for (size_t t = 1; t < threads; ++t) readers.emplace_back(read);
    read();
    for (std::thread& t : readers) t.join();
    MAPSERVER_RETURN_IF_ERROR(error);
    std::vector<StoredBlock> out;
    out.reserve(found.size());
    for (std::optional<StoredBlock>& block : found) {
      if (block) out.push_back(std::move(*block));
    }
    return out;
  }

  static constexpr size_t kParallelReads = 8;

  // A block the bucket's key listing named. Blocks are only ever deleted with their map, so one
  // that a get does not find was answered by a server that lags or recovers: it is read once
  // more. A block still not found then is skipped (nullopt), not an error: fault run 19 saw
  // a leader list a block whose message it could not load for good after servers were killed
  // with -9 (nats-server 2.9.10), and refusing it kept the node from ever loading the map. The
  // copy lacks that block until its writer writes it again.
  StatusOr<std::optional<StoredBlock>> ListedBlock(kvStore* kv, std::string_view map_id, const BlockPos& pos) {
    StatusOr<std::optional<StoredBlock>> block = BlockAt(kv, map_id, pos, nullptr);
    if (block.ok() && !block->has_value()) {
      std::this_thread::sleep_for(std::chrono::milliseconds(100));
      block = BlockAt(kv, map_id, pos, nullptr);
    }
    return block;
  }

  // The blocks stored in the map's bucket at revisions after `after_revision`, the later message
  // of a key read twice kept, in key order; nullopt when the bucket's stream no longer reaches
  // back that far (recreated, or history dropped) and everything must be read.
  StatusOr<std::optional<std::vector<StoredBlock>>> BlocksWrittenAfter(std::string_view map_id,
                                                                       uint64_t after_revision) {
    const std::string stream = "KV_" + BucketOf(map_id);
    const std::string prefix = "$KV." + BucketOf(map_id) + ".";
    jsCtx* js = connection->js();
    jsOptions o = connection->RequestOptions();
    jsErrCode jerr = static_cast<jsErrCode>(0);
    jsStreamInfo* info = nullptr;
    natsStatus s = js_GetStreamInfo(&info, js, stream.c_str(), &o, &jerr);
    if (s != NATS_OK) return jetstream::NatsError("stream info of " + stream, s, jerr);
    const uint64_t last = info->State.LastSeq;
    const int64_t created = info->Created;
    jsStreamInfo_Destroy(info);
    // A leader behind the counters read would answer "no message" for what it lacks, and the
    // blocks it lacks would be skipped as replaced ones.
    bool made_again = false;
    MAPSERVER_RETURN_IF_ERROR(CheckNotBehindCounters(map_id, last, created, &made_again));
    if (made_again || last < after_revision) return std::optional<std::vector<StoredBlock>>{};
    std::map<uint64_t, StoredBlock> by_code;
    for (uint64_t seq = after_revision + 1; seq <= last; ++seq) {
      o = connection->RequestOptions();
      natsMsg* msg = nullptr;
      s = js_GetMsg(&msg, js, stream.c_str(), seq, &o, &jerr);
      if (s == NATS_NOT_FOUND || jerr == JSNoMessageFoundErr) continue;  // replaced by a later write
      if (s != NATS_OK) return jetstream::NatsError("read of " + stream + " at " + std::to_string(seq), s, jerr);
      const std::string_view subject = natsMsg_GetSubject(msg);
      const char* operation = nullptr;
      const bool removed = natsMsgHeader_Get(msg, "KV-Operation", &operation) == NATS_OK;
      const std::optional<uint64_t> code =
          subject.substr(0, prefix.size()) == prefix ? MortonOfKey(subject.substr(prefix.size())) : std::nullopt;
      if (code && !removed) {
        const std::string_view value(natsMsg_GetData(msg), static_cast<size_t>(natsMsg_GetDataLength(msg)));
        std::optional<StoredBlock> block = DecodeBlock(PosOfMorton(*code), value, nullptr);
        if (!block) {
          natsMsg_Destroy(msg);
          return Unreadable(map_id, "block " + ToString(PosOfMorton(*code)));
        }
        by_code[*code] = std::move(*block);
      }
      natsMsg_Destroy(msg);
    }
    std::vector<StoredBlock> out;
    out.reserve(by_code.size());
    for (auto& [code, block] : by_code) out.push_back(std::move(block));
    return std::optional<std::vector<StoredBlock>>{std::move(out)};
  }
};

StatusOr<std::unique_ptr<JetStreamMapStore>> JetStreamMapStore::Connect(const JetStreamOptions& options) {
  auto impl = std::make_unique<Impl>();
  StatusOr<std::unique_ptr<jetstream::Connection>> connection = jetstream::Connection::Open(options);
  if (!connection.ok()) return connection.status();
  impl->connection = std::move(*connection);
  StatusOr<kvStore*> maps = impl->connection->OpenBucket(kMapsBucket, "mapserver map records");
  if (!maps.ok()) return maps.status();
  impl->maps = *maps;
  StatusOr<kvStore*> leases = impl->connection->OpenBucket(kLeasesBucket, "mapserver map write leases", options.lease_ttl_s);
  if (!leases.ok()) return leases.status();
  impl->leases_kv = *leases;
  impl->node_id = options.node_id;
  if (impl->node_id.empty()) {
    char host[256] = {};
    gethostname(host, sizeof(host) - 1);
    impl->node_id = std::string(host) + ":" + std::to_string(getpid());
  }
  Impl* raw = impl.get();
  impl->renewer = std::thread([raw] { raw->RenewLoop(); });
  return std::unique_ptr<JetStreamMapStore>(new JetStreamMapStore(std::move(impl)));
}

JetStreamMapStore::JetStreamMapStore(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
JetStreamMapStore::~JetStreamMapStore() = default;

StatusOr<WriterClaim> JetStreamMapStore::ClaimWriter(std::string_view map_id) {
  MAPSERVER_RETURN_IF_ERROR(ValidateId("map_id", map_id));
  return impl_->Claim(map_id);
}

void JetStreamMapStore::PauseLeaseRenewalForTest(bool paused) {
  std::lock_guard lock(impl_->mutex);
  impl_->renewal_paused = paused;
}

Status JetStreamMapStore::CreateMap(const MapRecord& record) {
  MAPSERVER_RETURN_IF_ERROR(ValidateId("map_id", record.id));
  StatusOr<uint64_t> created = KvWriteIf(impl_->maps, Hex(record.id), EncodeRecord(record), 0);
  if (created.status().code() == StatusCode::kAborted) return AlreadyExistsError("map '" + record.id + "' already exists");
  return created.status();
}

StatusOr<MapRecord> JetStreamMapStore::GetMap(std::string_view map_id) {
  StatusOr<std::optional<KvValue>> value = impl_->RecordOf(map_id);
  if (!value.ok()) return value.status();
  if (!value->has_value()) return NotFoundError("map '" + std::string(map_id) + "' not found");
  std::optional<MapRecord> record = DecodeRecord((*value)->bytes);
  if (!record) return Unreadable(map_id, "the record");
  return *record;
}

Status JetStreamMapStore::UpdateMap(const MapRecord& record) {
  for (int attempt = 0; attempt < kCasTries; ++attempt) {
    WaitBeforeCasTry(attempt);
    StatusOr<std::optional<KvValue>> value = impl_->RecordOf(record.id);
    if (!value.ok()) return value.status();
    if (!value->has_value()) return NotFoundError("map '" + record.id + "' not found");
    StatusOr<uint64_t> written = KvWriteIf(impl_->maps, Hex(record.id), EncodeRecord(record), (*value)->revision);
    if (written.status().code() != StatusCode::kAborted) return written.status();
  }
  return Status(StatusCode::kAborted, "map '" + record.id + "': its record kept changing meanwhile");
}

StatusOr<std::vector<MapRecord>> JetStreamMapStore::ListMaps() {
  StatusOr<std::vector<std::string>> keys = impl_->connection->KvKeysAtLeader(impl_->maps);
  if (!keys.ok()) return keys.status();
  std::vector<std::pair<std::string, MapRecord>> found;  // (MapPrefix(id), record)
  for (const std::string& key : *keys) {
    const std::optional<std::string> id = jetstream::Unhex(key);
    if (!id) continue;
    StatusOr<MapRecord> record = GetMap(*id);
    if (record.status().code() == StatusCode::kNotFound) continue;  // deleted meanwhile
    if (!record.ok()) return record.status();
    found.emplace_back(MapPrefix(*id), std::move(*record));
  }
  std::sort(found.begin(), found.end(), [](const auto& a, const auto& b) { return a.first < b.first; });
  std::vector<MapRecord> out;
  for (auto& [key, record] : found) out.push_back(std::move(record));
  return out;
}

Status JetStreamMapStore::DeleteMap(std::string_view map_id) {
  const std::shared_ptr<std::mutex> write_lock = impl_->WriteLock(map_id);
  std::lock_guard lock(*write_lock);
  StatusOr<std::optional<KvValue>> value = impl_->RecordOf(map_id);
  if (!value.ok()) return value.status();
  if (!value->has_value()) return NotFoundError("map '" + std::string(map_id) + "' not found");
  // The blocks first: a crash in between leaves a record without blocks, never blocks that a
  // map created later under the same id would find.
  impl_->ForgetBucket(map_id);
  impl_->WrittenOf(map_id).clear();
  impl_->ForgetCounters(map_id);
  const std::string bucket = Impl::BucketOf(map_id);
  const natsStatus s = js_DeleteKeyValue(impl_->connection->js(), bucket.c_str());
  if (s != NATS_OK && s != NATS_NOT_FOUND) return jetstream::NatsError("delete of bucket " + bucket, s);
  const natsStatus d = kvStore_Delete(impl_->maps, Hex(map_id).c_str());
  if (d != NATS_OK) return jetstream::NatsError("delete of the record of map '" + std::string(map_id) + "'", d);
  return Status::Ok();
}

StatusOr<MapCounters> JetStreamMapStore::GetCounters(std::string_view map_id) {
  StatusOr<kvStore*> kv = impl_->MapBucket(map_id);
  if (!kv.ok()) return kv.status();
  uint64_t revision = 0;
  StatusOr<CountersValue> value = impl_->CountersOf(*kv, map_id, &revision);
  if (!value.ok()) return value.status();
  impl_->RememberCounters(map_id, value->counters.version, revision);
  return value->counters;
}

StatusOr<std::optional<StoredBlock>> JetStreamMapStore::Get(std::string_view map_id, const BlockPos& pos) {
  MAPSERVER_RETURN_IF_ERROR(ValidateBlockPos(pos));
  StatusOr<kvStore*> kv = impl_->MapBucket(map_id);
  if (!kv.ok()) return kv.status();
  return impl_->BlockAt(*kv, map_id, pos, nullptr);
}

StatusOr<std::vector<std::optional<StoredBlock>>> JetStreamMapStore::MultiGet(std::string_view map_id,
                                                                              std::span<const BlockPos> positions) {
  for (const BlockPos& p : positions) MAPSERVER_RETURN_IF_ERROR(ValidateBlockPos(p));
  StatusOr<kvStore*> kv = impl_->MapBucket(map_id);
  if (!kv.ok()) return kv.status();
  std::vector<std::optional<StoredBlock>> out;
  out.reserve(positions.size());
  for (const BlockPos& p : positions) {
    StatusOr<std::optional<StoredBlock>> block = impl_->BlockAt(*kv, map_id, p, nullptr);
    if (!block.ok()) return block.status();
    out.push_back(std::move(*block));
  }
  return out;
}

Status JetStreamMapStore::Put(std::string_view map_id, const BlockWrite& write) {
  const std::shared_ptr<std::mutex> write_lock = impl_->WriteLock(map_id);
  std::lock_guard lock(*write_lock);
  StatusOr<kvStore*> kv = impl_->MapBucket(map_id);
  if (!kv.ok()) return kv.status();
  StatusOr<uint64_t> epoch = impl_->HoldLease(map_id);
  if (!epoch.ok()) return epoch.status();
  const std::span<const BlockWrite> writes(&write, 1);
  std::vector<uint64_t> revisions;
  MAPSERVER_RETURN_IF_ERROR(impl_->CheckWrites(*kv, map_id, writes, *epoch, &revisions));
  return impl_->WriteBlocks(*kv, map_id, writes, *epoch, revisions);
}

Status JetStreamMapStore::PutBatch(std::string_view map_id, std::span<const BlockWrite> writes,
                                   const MapCounters& counters, std::span<const RobotCheckpoint> checkpoints) {
  const std::shared_ptr<std::mutex> write_lock = impl_->WriteLock(map_id);
  std::lock_guard lock(*write_lock);
  StatusOr<kvStore*> kv = impl_->MapBucket(map_id);
  if (!kv.ok()) return kv.status();
  StatusOr<uint64_t> epoch = impl_->HoldLease(map_id);
  if (!epoch.ok()) return epoch.status();
  uint64_t counters_revision = 0;
  StatusOr<CountersValue> stored = impl_->CountersOf(*kv, map_id, &counters_revision);
  if (!stored.ok()) return stored.status();
  MAPSERVER_RETURN_IF_ERROR(Impl::CheckEpoch(map_id, "the counters", stored->epoch, *epoch));
  MAPSERVER_RETURN_IF_ERROR(CheckCounters(map_id, counters, stored->counters));
  for (const RobotCheckpoint& c : checkpoints) MAPSERVER_RETURN_IF_ERROR(ValidateId("robot_id", c.robot_id));
  std::vector<uint64_t> revisions;
  MAPSERVER_RETURN_IF_ERROR(impl_->CheckWrites(*kv, map_id, writes, *epoch, &revisions, /*optimistic_creates=*/true));
  MAPSERVER_RETURN_IF_ERROR(impl_->WriteBlocks(*kv, map_id, writes, *epoch, revisions));
  // The checkpoints under a new generation, then the switch to it with the counters.
  CountersValue next = *stored;
  next.counters = counters;
  next.epoch = *epoch;
  next.generation = stored->generation + 1;
  std::vector<std::string> replaced;
  for (const RobotCheckpoint& c : checkpoints) {
    const uint64_t parts = std::max<uint64_t>(1, (c.bytes.size() + kCheckpointPartBytes - 1) / kCheckpointPartBytes);
    for (uint64_t part = 0; part < parts; ++part) {
      const std::string_view bytes = std::string_view(c.bytes).substr(part * kCheckpointPartBytes, kCheckpointPartBytes);
      const natsStatus s = kvStore_Put(nullptr, *kv, CheckpointKey(c.robot_id, next.generation, part).c_str(), bytes.data(),
                                       static_cast<int>(bytes.size()));
      if (s != NATS_OK) return jetstream::NatsError("checkpoint of robot '" + c.robot_id + "'", s);
    }
    if (auto old = stored->checkpoints.find(c.robot_id); old != stored->checkpoints.end()) {
      for (uint64_t part = 0; part < old->second.parts; ++part) {
        replaced.push_back(CheckpointKey(c.robot_id, old->second.generation, part));
      }
    }
    next.checkpoints[c.robot_id] = {next.generation, parts};
  }
  for (int attempt = 0;; ++attempt) {
    StatusOr<uint64_t> written = KvWriteIf(*kv, kCountersKey, next.Encode(), counters_revision);
    if (written.ok()) break;
    if (written.status().code() != StatusCode::kAborted || attempt == Impl::kStaleReadRetries) return written.status();
    // Perhaps a stale read (see WriteBlocks): the rules again on a fresh one.
    std::this_thread::sleep_for(std::chrono::milliseconds(10 * (attempt + 1)));
    StatusOr<CountersValue> fresh = impl_->CountersOf(*kv, map_id, &counters_revision);
    if (!fresh.ok()) return fresh.status();
    MAPSERVER_RETURN_IF_ERROR(Impl::CheckEpoch(map_id, "the counters", fresh->epoch, *epoch));
    MAPSERVER_RETURN_IF_ERROR(CheckCounters(map_id, counters, fresh->counters));
    if (fresh->generation != stored->generation) {
      return Status(StatusCode::kAborted, "map '" + std::string(map_id) + "': the counters changed meanwhile");
    }
  }
  for (const std::string& key : replaced) kvStore_Delete(*kv, key.c_str());  // best effort: unreferenced now
  return Status::Ok();
}

StatusOr<std::vector<RobotCheckpoint>> JetStreamMapStore::Checkpoints(std::string_view map_id) {
  StatusOr<kvStore*> kv = impl_->MapBucket(map_id);
  if (!kv.ok()) return kv.status();
  StatusOr<CountersValue> value = impl_->CountersOf(*kv, map_id, nullptr);
  if (!value.ok()) return value.status();
  std::vector<RobotCheckpoint> out;
  for (const auto& [robot, where] : value->checkpoints) {
    RobotCheckpoint checkpoint{robot, ""};
    for (uint64_t part = 0; part < where.parts; ++part) {
      StatusOr<std::optional<KvValue>> bytes =
          impl_->connection->KvGet(*kv, CheckpointKey(robot, where.generation, part));
      if (!bytes.ok()) return bytes.status();
      if (!bytes->has_value()) return Unreadable(map_id, "the checkpoint of robot '" + robot + "'");
      checkpoint.bytes += (*bytes)->bytes;
    }
    out.push_back(std::move(checkpoint));
  }
  return out;
}

Status JetStreamMapStore::ScanRegion(std::string_view map_id, const BlockBox& box, const BlockVisitor& visit) {
  MAPSERVER_RETURN_IF_ERROR(ValidateBlockBox(box));
  StatusOr<kvStore*> kv = impl_->MapBucket(map_id);
  if (!kv.ok()) return kv.status();
  StatusOr<std::vector<StoredBlock>> blocks =
      impl_->BlocksWhere(*kv, map_id, [&](const BlockPos& p) { return box.Contains(p); });
  if (!blocks.ok()) return blocks.status();
  for (const StoredBlock& b : *blocks) {
    if (!visit(b)) break;
  }
  return Status::Ok();
}

Status JetStreamMapStore::Changes(std::string_view map_id, uint64_t since_version, const BlockVisitor& visit) {
  StatusOr<kvStore*> kv = impl_->MapBucket(map_id);
  if (!kv.ok()) return kv.status();
  // Since a version whose counters this node read: only the bucket's messages after them.
  std::optional<std::vector<StoredBlock>> written_after;
  if (const std::optional<uint64_t> revision = impl_->CountersRevisionAt(map_id, since_version)) {
    StatusOr<std::optional<std::vector<StoredBlock>>> after = impl_->BlocksWrittenAfter(map_id, *revision);
    if (!after.ok()) return after.status();
    written_after = std::move(*after);
  }
  StatusOr<std::vector<StoredBlock>> blocks =
      written_after ? StatusOr<std::vector<StoredBlock>>(std::move(*written_after))
                    : impl_->BlocksWhere(*kv, map_id, [](const BlockPos&) { return true; });
  if (!blocks.ok()) return blocks.status();
  std::vector<StoredBlock> newer;
  for (StoredBlock& b : *blocks) {
    if (b.version > since_version) newer.push_back(std::move(b));
  }
  // Ascending by version, ties by key: the blocks came in key order, and the sort is stable.
  std::stable_sort(newer.begin(), newer.end(), [](const StoredBlock& a, const StoredBlock& b) { return a.version < b.version; });
  for (const StoredBlock& b : newer) {
    if (!visit(b)) break;
  }
  return Status::Ok();
}

// ---------------------------------------------------------------------------------------------
// JetStreamRobotStore

namespace {

using RobotKey = std::pair<std::string, std::string>;  // (MapPrefix(map id), MapPrefix(robot id))

std::string EncodeRobots(const std::map<RobotKey, RobotRecord>& robots) {
  std::string out;
  AppendBigEndian64(out, robots.size());
  for (const auto& [key, r] : robots) {
    PutBytes(out, r.map_id);
    PutBytes(out, r.robot_id);
    PutBytes(out, r.value);
  }
  return out;
}

std::optional<std::map<RobotKey, RobotRecord>> DecodeRobots(std::string_view bytes) {
  Reader in(bytes);
  uint64_t n = 0;
  if (!in.U64(&n)) return std::nullopt;
  std::map<RobotKey, RobotRecord> out;
  for (uint64_t i = 0; i < n; ++i) {
    RobotRecord r;
    if (!in.Bytes(&r.map_id) || !in.Bytes(&r.robot_id) || !in.Bytes(&r.value)) return std::nullopt;
    out[{MapPrefix(r.map_id), MapPrefix(r.robot_id)}] = std::move(r);
  }
  if (!in.AtEnd()) return std::nullopt;
  return out;
}

}  // namespace

struct JetStreamRobotStore::Impl {
  std::unique_ptr<jetstream::Connection> connection;
  kvStore* kv = nullptr;
  ~Impl() { kvStore_Destroy(kv); }

  StatusOr<std::map<RobotKey, RobotRecord>> Load(uint64_t* revision) {
    StatusOr<std::optional<KvValue>> value = connection->KvGet(kv, kRobotsKey);
    if (!value.ok()) return value.status();
    *revision = value->has_value() ? (*value)->revision : 0;
    if (!value->has_value()) return std::map<RobotKey, RobotRecord>{};
    std::optional<std::map<RobotKey, RobotRecord>> robots = DecodeRobots((*value)->bytes);
    if (!robots) return DataLossError("jetstream robot store: the registered robots are unreadable");
    return *robots;
  }

  // Reads, changes and writes back the whole set, again when another writer came in between.
  Status Change(const std::function<void(std::map<RobotKey, RobotRecord>&)>& change) {
    for (int attempt = 0; attempt < kCasTries; ++attempt) {
      WaitBeforeCasTry(attempt);
      uint64_t revision = 0;
      StatusOr<std::map<RobotKey, RobotRecord>> robots = Load(&revision);
      if (!robots.ok()) return robots.status();
      change(*robots);
      StatusOr<uint64_t> written = KvWriteIf(kv, kRobotsKey, EncodeRobots(*robots), revision);
      if (written.status().code() != StatusCode::kAborted) return written.status();
    }
    return Status(StatusCode::kAborted, "jetstream robot store: the registered robots kept changing meanwhile");
  }
};

StatusOr<std::unique_ptr<JetStreamRobotStore>> JetStreamRobotStore::Connect(const JetStreamOptions& options) {
  auto impl = std::make_unique<Impl>();
  StatusOr<std::unique_ptr<jetstream::Connection>> connection = jetstream::Connection::Open(options);
  if (!connection.ok()) return connection.status();
  impl->connection = std::move(*connection);
  StatusOr<kvStore*> kv = impl->connection->OpenBucket(kRobotsBucket, "mapserver registered robots");
  if (!kv.ok()) return kv.status();
  impl->kv = *kv;
  return std::unique_ptr<JetStreamRobotStore>(new JetStreamRobotStore(std::move(impl)));
}

JetStreamRobotStore::JetStreamRobotStore(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
JetStreamRobotStore::~JetStreamRobotStore() = default;

Status JetStreamRobotStore::PutAll(std::span<const RobotRecord> records) {
  for (const RobotRecord& r : records) {
    MAPSERVER_RETURN_IF_ERROR(ValidateId("map_id", r.map_id));
    MAPSERVER_RETURN_IF_ERROR(ValidateId("robot_id", r.robot_id));
  }
  return impl_->Change([&](std::map<RobotKey, RobotRecord>& robots) {
    for (const RobotRecord& r : records) robots[{MapPrefix(r.map_id), MapPrefix(r.robot_id)}] = r;
  });
}

Status JetStreamRobotStore::Delete(std::string_view map_id, std::string_view robot_id) {
  MAPSERVER_RETURN_IF_ERROR(ValidateId("map_id", map_id));
  MAPSERVER_RETURN_IF_ERROR(ValidateId("robot_id", robot_id));
  return impl_->Change([&](std::map<RobotKey, RobotRecord>& robots) { robots.erase({MapPrefix(map_id), MapPrefix(robot_id)}); });
}

StatusOr<std::vector<RobotRecord>> JetStreamRobotStore::List() {
  uint64_t revision = 0;
  StatusOr<std::map<RobotKey, RobotRecord>> robots = impl_->Load(&revision);
  if (!robots.ok()) return robots.status();
  std::vector<RobotRecord> out;
  out.reserve(robots->size());
  for (auto& [key, r] : *robots) out.push_back(std::move(r));
  return out;
}

}  // namespace mapserver::storage
