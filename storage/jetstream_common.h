// What the JetStream storage implementations share (jetstream_scan_log.cc,
// jetstream_map_store.cc): one connection with its JetStream context, names for any map id,
// NATS errors as ours, and the key-value calls they make. Internal to storage/.
// Thread-safety: a JetStreamConnection may be used by many threads at once (the NATS client is).
#pragma once

#include <nats/nats.h>

#include <memory>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "common/status.h"
#include "storage/jetstream_options.h"

namespace mapserver::storage::jetstream {

std::string Hex(std::string_view bytes);
std::optional<std::string> Unhex(std::string_view hex);
// 128 bits of the map id as 32 hex digits: stream and bucket names must be short and of
// [A-Za-z0-9_-]; map ids are any 1..255 bytes.
std::string NameHashOf(std::string_view map_id);

// UNAVAILABLE naming the operation, with the NATS and JetStream error texts.
Status NatsError(std::string_view op, natsStatus s, jsErrCode jerr = static_cast<jsErrCode>(0));

// A key's value and revision; nullopt when the key is absent (or deleted).
struct KvValue {
  std::string bytes;
  uint64_t revision = 0;
};

class Connection {
 public:
  // UNAVAILABLE naming the url when no server answers.
  static StatusOr<std::unique_ptr<Connection>> Open(const JetStreamOptions& options);
  ~Connection();
  Connection(const Connection&) = delete;
  Connection& operator=(const Connection&) = delete;

  jsCtx* js() const { return js_; }
  const JetStreamOptions& options() const { return options_; }
  // Options of one JetStream request (its timeout).
  jsOptions RequestOptions() const;

  // OK when JetStream answers a request (its account information) within `timeout_s`: a server
  // reachable and, in a cluster, a meta leader elected (a quorum).
  Status Ping(double timeout_s) const;

  // The bucket, created (file storage, history 1, the options' replicas, entries expiring
  // `ttl_s` after their last write; 0: never) when missing.
  // Its gets are answered by the bucket stream's leader, never by a replica that lags (which a
  // direct get may ask: a node loading a map would hold older blocks under newer counters).
  StatusOr<kvStore*> OpenBucket(const std::string& bucket, const std::string& description, double ttl_s = 0);

  // The key's value as the bucket stream's leader holds it; nullopt when the leader says it
  // holds none (or the key was deleted). UNAVAILABLE for any other answer, "stream not found"
  // included (a server that does not know the stream yet answers so).
  StatusOr<std::optional<KvValue>> KvGet(kvStore* kv, const std::string& key) const;

  // Every key of the bucket, deleted ones included (their gets find nothing), as the stream's
  // leader lists them; `last_seq` and `created` (if given): the stream's last sequence and
  // creation time (ns since the epoch) in the same answer.
  StatusOr<std::vector<std::string>> KvKeysAtLeader(kvStore* kv, uint64_t* last_seq = nullptr,
                                                    int64_t* created = nullptr);

  // A write of KvWriteAll: `bytes` at `key` if its revision is still `revision` (0: absent).
  struct KvWrite {
    std::string key;
    std::string bytes;
    uint64_t revision = 0;
  };
  // The outcome of each write, in order: the new revision, ABORTED when another writer came
  // first, or the error.
  using KvWriteResults = std::vector<StatusOr<uint64_t>>;
  // The writes into `bucket` as KvWriteIf would do them one by one, but published at once with
  // at most `in_flight` awaiting their acks (one round trip for many writes rather than one
  // each). Every write has its outcome when it returns; the keys must differ.
  KvWriteResults KvWriteAll(const std::string& bucket, const std::vector<KvWrite>& writes, int in_flight = 256);

 private:
  explicit Connection(const JetStreamOptions& options) : options_(options) {}
  // `kv` (consumed) as a bucket whose stream allows no direct gets, its config changed if need be.
  StatusOr<kvStore*> ReadingFromLeader(kvStore* kv, const std::string& bucket);
  JetStreamOptions options_;
  natsConnection* nc_ = nullptr;
  jsCtx* js_ = nullptr;
};

// Writes `bytes` at `key` if its revision is still `revision` (0: the key must be absent).
// ABORTED when another writer came first.
StatusOr<uint64_t> KvWriteIf(kvStore* kv, const std::string& key, std::string_view bytes, uint64_t revision);
// Every key of the bucket (none for an empty one), as its watcher (an ordered consumer) lists them.
StatusOr<std::vector<std::string>> KvKeys(kvStore* kv);

}  // namespace mapserver::storage::jetstream
