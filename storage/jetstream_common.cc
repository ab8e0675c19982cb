#include "storage/jetstream_common.h"

#include <mutex>
#include <unordered_map>

#include <algorithm>
#include <cstdio>

// GCC 12 reports a false -Wrestrict inside std::operator+(const char*, std::string&&) when
// inlined (GCC bug 105329); the error messages here are built that way.
#if defined(__GNUC__) && !defined(__clang__)
#pragma GCC diagnostic ignored "-Wrestrict"
#endif

namespace mapserver::storage::jetstream {

std::string Hex(std::string_view bytes) {
  static constexpr char kDigits[] = "0123456789abcdef";
  std::string out;
  out.reserve(2 * bytes.size());
  for (const char c : bytes) {
    const auto b = static_cast<unsigned char>(c);
    out.push_back(kDigits[b >> 4]);
    out.push_back(kDigits[b & 15]);
  }
  return out;
}

std::optional<std::string> Unhex(std::string_view hex) {
  if (hex.size() % 2 != 0) return std::nullopt;
  const auto nibble = [](char c) -> int {
    if (c >= '0' && c <= '9') return c - '0';
    if (c >= 'a' && c <= 'f') return c - 'a' + 10;
    return -1;
  };
  std::string out;
  for (size_t i = 0; i < hex.size(); i += 2) {
    const int hi = nibble(hex[i]), lo = nibble(hex[i + 1]);
    if (hi < 0 || lo < 0) return std::nullopt;
    out.push_back(static_cast<char>(hi * 16 + lo));
  }
  return out;
}

std::string NameHashOf(std::string_view map_id) {
  // Two FNV-1a hashes with different offsets (the second with an extra mix).
  uint64_t a = 0xcbf29ce484222325ull, b = 0x84222325cbf29ce4ull;
  for (const char c : map_id) {
    a = (a ^ static_cast<unsigned char>(c)) * 0x100000001b3ull;
    b = (b ^ static_cast<unsigned char>(c)) * 0x100000001b3ull;
    b ^= b >> 29;
  }
  char text[33];
  std::snprintf(text, sizeof(text), "%016llx%016llx", static_cast<unsigned long long>(a), static_cast<unsigned long long>(b));
  return text;
}

Status NatsError(std::string_view op, natsStatus s, jsErrCode jerr) {
  std::string message = "jetstream " + std::string(op) + ": " + natsStatus_GetText(s);
  if (jerr != 0) message += " (JetStream error " + std::to_string(static_cast<int>(jerr)) + ")";
  const char* detail = nats_GetLastError(nullptr);
  if (detail != nullptr && *detail != '\0') message += ": " + std::string(detail);
  return UnavailableError(message);
}

StatusOr<std::unique_ptr<Connection>> Connection::Open(const JetStreamOptions& options) {
  std::unique_ptr<Connection> c(new Connection(options));
  natsOptions* opts = nullptr;
  natsStatus s = natsOptions_Create(&opts);
  // One url, or a cluster's servers separated by commas.
  std::vector<std::string> urls;
  for (size_t start = 0; start <= options.url.size();) {
    const size_t comma = std::min(options.url.find(',', start), options.url.size());
    if (comma > start) urls.push_back(options.url.substr(start, comma - start));
    start = comma + 1;
  }
  std::vector<const char*> servers;
  for (const std::string& u : urls) servers.push_back(u.c_str());
  if (s == NATS_OK) s = natsOptions_SetServers(opts, servers.data(), static_cast<int>(servers.size()));
  if (s == NATS_OK) s = natsOptions_SetTimeout(opts, static_cast<int64_t>(1000.0 * options.request_timeout_s));
  if (s == NATS_OK) s = natsConnection_Connect(&c->nc_, opts);
  natsOptions_Destroy(opts);
  if (s != NATS_OK) return NatsError("connect to " + options.url, s);
  jsOptions js_options = c->RequestOptions();
  s = natsConnection_JetStream(&c->js_, c->nc_, &js_options);
  if (s != NATS_OK) return NatsError("JetStream context on " + options.url, s);
  return c;
}

Connection::~Connection() {
  jsCtx_Destroy(js_);
  if (nc_ != nullptr) {
    natsConnection_Close(nc_);
    natsConnection_Destroy(nc_);
  }
}

jsOptions Connection::RequestOptions() const {
  jsOptions o;
  jsOptions_Init(&o);
  o.Wait = static_cast<int64_t>(1000.0 * options_.request_timeout_s);
  return o;
}

Status Connection::Ping(double timeout_s) const {
  jsOptions o;
  jsOptions_Init(&o);
  o.Wait = static_cast<int64_t>(1000.0 * timeout_s);
  jsAccountInfo* info = nullptr;
  jsErrCode jerr = static_cast<jsErrCode>(0);
  const natsStatus s = js_GetAccountInfo(&info, js_, &o, &jerr);
  if (s != NATS_OK) return NatsError("account information from " + options_.url, s, jerr);
  jsAccountInfo_Destroy(info);
  return Status::Ok();
}

StatusOr<kvStore*> Connection::OpenBucket(const std::string& bucket, const std::string& description, double ttl_s) {
  kvStore* kv = nullptr;
  natsStatus s = js_KeyValue(&kv, js_, bucket.c_str());
  if (s != NATS_OK) {
    kvConfig cfg;
    kvConfig_Init(&cfg);
    cfg.Bucket = bucket.c_str();
    cfg.Description = description.c_str();
    cfg.History = 1;
    cfg.StorageType = js_FileStorage;
    cfg.Replicas = options_.replicas;
    cfg.TTL = static_cast<int64_t>(1e9 * ttl_s);
    s = js_CreateKeyValue(&kv, js_, &cfg);
    if (s != NATS_OK) s = js_KeyValue(&kv, js_, bucket.c_str());  // created by another node meanwhile
  }
  if (s != NATS_OK) return NatsError("bucket " + bucket + " (" + description + ")", s);
  return ReadingFromLeader(kv, bucket);
}

StatusOr<kvStore*> Connection::ReadingFromLeader(kvStore* kv, const std::string& bucket) {
  kvStore_Destroy(kv);  // opened before the check below: it may still use direct gets
  const std::string stream = "KV_" + bucket;
  jsOptions o = RequestOptions();
  jsErrCode jerr = static_cast<jsErrCode>(0);
  jsStreamInfo* info = nullptr;
  natsStatus s = js_GetStreamInfo(&info, js_, stream.c_str(), &o, &jerr);
  if (s != NATS_OK) return NatsError("stream info of " + stream, s, jerr);
  if (info->Config->AllowDirect) {
    jsStreamConfig config = *info->Config;  // its strings stay `info`'s until it is destroyed
    config.AllowDirect = false;
    jsStreamInfo* updated = nullptr;
    o = RequestOptions();
    s = js_UpdateStream(&updated, js_, &config, &o, &jerr);
    jsStreamInfo_Destroy(updated);
  }
  jsStreamInfo_Destroy(info);
  if (s != NATS_OK) return NatsError("update of " + stream + " to leader reads", s, jerr);
  // Opened again, after the stream allows no direct gets (whoever switched it): the handle's
  // gets follow the config it reads now, and no node switches it back.
  kv = nullptr;
  s = js_KeyValue(&kv, js_, bucket.c_str());
  if (s != NATS_OK) return NatsError("bucket " + bucket, s);
  return kv;
}

StatusOr<std::vector<std::string>> Connection::KvKeysAtLeader(kvStore* kv, uint64_t* last_seq, int64_t* created) {
  const std::string bucket = kvStore_Bucket(kv);
  const std::string stream = "KV_" + bucket;
  const std::string filter = "$KV." + bucket + ".>";
  jsOptions o = RequestOptions();
  o.Stream.Info.SubjectsFilter = filter.c_str();
  jsErrCode jerr = static_cast<jsErrCode>(0);
  jsStreamInfo* info = nullptr;
  const natsStatus s = js_GetStreamInfo(&info, js_, stream.c_str(), &o, &jerr);
  if (s != NATS_OK) return NatsError("key listing of " + stream, s, jerr);
  std::vector<std::string> keys;
  if (last_seq != nullptr) *last_seq = info->State.LastSeq;
  if (created != nullptr) *created = info->Created;
  const jsStreamStateSubjects* subjects = info->State.Subjects;
  const int64_t listed = subjects != nullptr ? subjects->Count : 0;
  if (listed < info->State.NumSubjects) {
    // More keys than one stream-info answer lists: the watcher's listing, which a lagging
    // replica may answer, is the one left.
    jsStreamInfo_Destroy(info);
    return KvKeys(kv);
  }
  const size_t prefix = filter.size() - 1;
  keys.reserve(static_cast<size_t>(listed));
  for (int64_t i = 0; i < listed; ++i) {
    const std::string_view subject = subjects->List[i].Subject;
    if (subject.size() > prefix) keys.emplace_back(subject.substr(prefix));
  }
  jsStreamInfo_Destroy(info);
  return keys;
}

namespace {

// The acks of KvWriteAll's publishes, by subject.
struct PendingWrites {
  std::mutex mutex;
  std::unordered_map<std::string, size_t> index_of_subject;
  Connection::KvWriteResults* results = nullptr;
};

void OnWriteAck(jsCtx*, natsMsg* msg, jsPubAck* ack, jsPubAckErr* error, void* closure) {
  auto& pending = *static_cast<PendingWrites*>(closure);
  std::lock_guard lock(pending.mutex);
  const auto it = pending.index_of_subject.find(natsMsg_GetSubject(msg));
  if (it != pending.index_of_subject.end()) {
    StatusOr<uint64_t>& result = (*pending.results)[it->second];
    if (error == nullptr && ack != nullptr) {
      result = ack->Sequence;
    } else if (error != nullptr && error->ErrCode == JSStreamWrongLastSequenceErr) {
      result = Status(StatusCode::kAborted, std::string(natsMsg_GetSubject(msg)) + " changed meanwhile");
    } else {
      result = NatsError(std::string("write of ") + natsMsg_GetSubject(msg), error != nullptr ? error->Err : NATS_ERR,
                         error != nullptr ? error->ErrCode : static_cast<jsErrCode>(0));
    }
  }
  natsMsg_Destroy(msg);
}

}  // namespace

Connection::KvWriteResults Connection::KvWriteAll(const std::string& bucket, const std::vector<KvWrite>& writes,
                                                  int in_flight) {
  KvWriteResults results(writes.size(), StatusOr<uint64_t>(UnavailableError("write of bucket " + bucket + ": no ack")));
  if (writes.empty()) return results;
  PendingWrites pending;
  pending.results = &results;
  const std::string prefix = "$KV." + bucket + ".";
  for (size_t i = 0; i < writes.size(); ++i) pending.index_of_subject.emplace(prefix + writes[i].key, i);
  // A context of its own: its ack handler routes this call's acks, and it is destroyed after.
  jsOptions o = RequestOptions();
  o.PublishAsync.MaxPending = in_flight;
  o.PublishAsync.AckHandler = OnWriteAck;
  o.PublishAsync.AckHandlerClosure = &pending;
  o.PublishAsync.StallWait = o.Wait;  // a full window waits for acks, up to a request's timeout
  jsCtx* js = nullptr;
  natsStatus s = natsConnection_JetStream(&js, nc_, &o);
  if (s != NATS_OK) {
    const Status error = NatsError("JetStream context for writes to " + bucket, s);
    for (auto& r : results) r = error;
    return results;
  }
  for (size_t i = 0; i < writes.size(); ++i) {
    natsMsg* msg = nullptr;
    s = natsMsg_Create(&msg, (prefix + writes[i].key).c_str(), nullptr, writes[i].bytes.data(),
                       static_cast<int>(writes[i].bytes.size()));
    jsPubOptions po;
    jsPubOptions_Init(&po);
    if (writes[i].revision == 0) {
      po.ExpectNoMessage = true;
    } else {
      po.ExpectLastSubjectSeq = writes[i].revision;
    }
    if (s == NATS_OK) s = js_PublishMsgAsync(js, &msg, &po);
    natsMsg_Destroy(msg);  // no-op once the library owns it
    if (s != NATS_OK) {
      std::lock_guard lock(pending.mutex);
      results[i] = NatsError("write of key " + writes[i].key, s);
    }
  }
  jsPubOptions wait;
  jsPubOptions_Init(&wait);
  wait.MaxWait = o.Wait;
  if (js_PublishAsyncComplete(js, &wait) != NATS_OK) {
    // Acks that did not come in time: those writes keep their "no ack" error. Taking them off
    // the context means no handler runs for them; one running now is waited for (the context
    // counts it until its handler returns), so none touches `pending` after this call.
    natsMsgList unacked{};
    if (js_PublishAsyncGetPendingList(&unacked, js) == NATS_OK) natsMsgList_Destroy(&unacked);
    (void)js_PublishAsyncComplete(js, &wait);
  }
  jsCtx_Destroy(js);
  std::lock_guard lock(pending.mutex);
  return results;
}

StatusOr<std::optional<KvValue>> Connection::KvGet(kvStore* kv, const std::string& key) const {
  const std::string bucket = kvStore_Bucket(kv);
  const std::string stream = "KV_" + bucket;
  const std::string subject = "$KV." + bucket + "." + key;
  jsOptions o = RequestOptions();
  jsErrCode jerr = static_cast<jsErrCode>(0);
  natsMsg* msg = nullptr;
  const natsStatus s = js_GetLastMsg(&msg, js_, stream.c_str(), subject.c_str(), &o, &jerr);
  // Absent only when the stream's leader says it holds no message of the key: a "stream not
  // found" (also a 404, from a server that does not know the stream yet) is no answer.
  if (jerr == JSNoMessageFoundErr) return std::optional<KvValue>{};
  if (s != NATS_OK) return NatsError("get of key " + key, s == NATS_NOT_FOUND ? NATS_ERR : s, jerr);
  const char* operation = nullptr;
  const bool removed = natsMsgHeader_Get(msg, "KV-Operation", &operation) == NATS_OK;
  std::optional<KvValue> value;
  if (!removed) {
    value = KvValue{std::string(natsMsg_GetData(msg), static_cast<size_t>(natsMsg_GetDataLength(msg))),
                    natsMsg_GetSequence(msg)};
  }
  natsMsg_Destroy(msg);
  return value;
}

StatusOr<uint64_t> KvWriteIf(kvStore* kv, const std::string& key, std::string_view bytes, uint64_t revision) {
  uint64_t written = 0;
  const natsStatus s =
      revision == 0 ? kvStore_Create(&written, kv, key.c_str(), bytes.data(), static_cast<int>(bytes.size()))
                    : kvStore_Update(&written, kv, key.c_str(), bytes.data(), static_cast<int>(bytes.size()), revision);
  if (s == NATS_OK) return written;
  // A lost compare-and-set comes back as JetStream's "wrong last sequence" error.
  const char* detail = nats_GetLastError(nullptr);
  if (detail != nullptr && std::string_view(detail).find("wrong last sequence") != std::string_view::npos) {
    return Status(StatusCode::kAborted, "key " + key + " changed meanwhile");
  }
  return NatsError("write of key " + key, s);
}

StatusOr<std::vector<std::string>> KvKeys(kvStore* kv) {
  kvKeysList list{};
  const natsStatus s = kvStore_Keys(&list, kv, nullptr);
  if (s == NATS_NOT_FOUND) return std::vector<std::string>{};
  if (s != NATS_OK) return NatsError("key listing", s);
  std::vector<std::string> keys;
  keys.reserve(static_cast<size_t>(list.Count));
  for (int i = 0; i < list.Count; ++i) keys.emplace_back(list.Keys[i]);
  kvKeysList_Destroy(&list);
  return keys;
}

}  // namespace mapserver::storage::jetstream
