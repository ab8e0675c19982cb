// A ScanLog on NATS JetStream (storage.engine "jetstream"; SharedByNodes): the same semantics
// as the RocksDB log (scan_log.h), on a stream that several nodes append to and replay from.
//
// Layout, per map (names from a 128-bit hash of the map id, which is stored in the stream's
// description and checked, so two ids that hash alike fail loudly instead of sharing a log):
//   stream  MAPLOG_<hash>, subjects maplog.<hash>.<robot id in hex>.<seq>: one subject per frame,
//           the stream sequence is the log position (1, 2, ... never reused: JetStream keeps
//           counting after a purge). Each message carries Nats-Msg-Id <robot hex>.<seq> (the
//           stream's duplicate window catches a resend at once) and is published with
//           Nats-Expected-Last-Subject-Sequence: 0, so a frame is stored at most once while held,
//           whichever node sends it.
//   KV      MAPROBOTS_<hash>, key = robot id in hex, value = the robot's last durable seq, its
//           position and the seq ranges it skipped; updated after every stored frame, so
//           LastFor and the skipped-seq rule survive Release (a purge of the stream's prefix).
// A frame is acknowledged (`done`) only after JetStream's PubAck and the robot's KV update.
//
// Known limits: Append publishes synchronously (one round trip per frame;
// `done` runs on the caller's thread); Replay reads one message per request; a node that died
// between a PubAck and the KV update leaves the robot's KV entry behind the stream until that
// robot's next append finds the stored frame (the subject check) and mends it.
//
// Thread-safety: every method may be called concurrently; appends of one robot of one map are
// serialised in this process, and across processes by the KV entry's revision (CAS) and the
// per-frame subject check.
#pragma once

#include <memory>
#include <string>

#include "storage/jetstream_options.h"
#include "storage/scan_log.h"

namespace mapserver::storage {

class JetStreamScanLog final : public ScanLog {
 public:
  // Connects; UNAVAILABLE naming the url when no server answers.
  static StatusOr<std::unique_ptr<JetStreamScanLog>> Connect(const JetStreamOptions& options);
  ~JetStreamScanLog() override;

  void Append(std::string_view map_id, const FrameId& frame, std::string bytes, AppendDone done) override;
  StatusOr<std::optional<uint64_t>> LastFor(std::string_view map_id, std::string_view robot_id) override;
  StatusOr<LogPosition> LastPosition(std::string_view map_id) override;
  Status Replay(std::string_view map_id, LogPosition from_position, const RecordVisitor& visit) override;
  Status Release(std::string_view map_id, LogPosition upto_position) override;
  StatusOr<LogStats> Stats(std::string_view map_id) override;
  bool SharedByNodes() const override { return true; }

  // OK when JetStream answers within `timeout_s` (a reachable server with a quorum).
  Status Ping(double timeout_s) const;

  struct Impl;

 private:
  explicit JetStreamScanLog(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

}  // namespace mapserver::storage
