// The durable scan log of the fleet map server (DESIGN §2, §7, §8): every acknowledged frame is
// in it until the map store has made its effect durable and Release trims it.
//
// Per map the log is a sequence of records at increasing positions (types.h). A frame id
// (robot, seq) is an idempotency key: appending a frame whose seq is already durable stores
// nothing and reports the original position with `duplicate` set. Seqs of one robot must
// increase: the seqs a robot skipped are remembered, and a skipped seq sent late (below the last
// durable one, never stored) is refused with INVALID_ARGUMENT naming `seq`, never acknowledged.
// Any other seq at or below the robot's last durable seq is a duplicate.
//
// Thread-safety: every method may be called concurrently. `done` callbacks may run on an
// internal thread; they must not block for long and must not wait for another Append.
#pragma once

#include <cstdint>
#include <functional>
#include <optional>
#include <string>
#include <string_view>

#include "common/status.h"
#include "storage/types.h"

namespace mapserver::storage {

// What a map's log holds now (ScanLog::Stats).
struct LogStats {
  LogPosition first_position = 0;  // of the oldest record held (0: none)
  LogPosition last_position = 0;   // of the last record ever stored (0: none)
  std::optional<uint64_t> stored_bytes;  // the log's bytes where the engine says (JetStream)
};

class ScanLog {
 public:
  using AppendDone = std::function<void(StatusOr<AppendResult>)>;
  // Returns false to stop the replay early.
  using RecordVisitor = std::function<bool(const LogRecord&)>;

  virtual ~ScanLog() = default;

  // Appends one frame's bytes to the log of `map_id`. `done` is called exactly once: with the
  // record's position when it is durable (or with the original's, for a duplicate), or with an
  // error, after which nothing was stored. Errors: INVALID_ARGUMENT for an empty or over-long
  // map or robot id, seq 0, or a skipped seq sent late (see above); UNAVAILABLE (or the mapped storage error) when the write failed.
  virtual void Append(std::string_view map_id, const FrameId& frame, std::string bytes,
                      AppendDone done) = 0;

  // The robot's last durable seq in this map's log (kept after Release); nullopt if none.
  virtual StatusOr<std::optional<uint64_t>> LastFor(std::string_view map_id,
                                                    std::string_view robot_id) = 0;

  // The position of the last record ever stored (0 if none).
  virtual StatusOr<LogPosition> LastPosition(std::string_view map_id) = 0;

  // Delivers the records at positions >= `from_position` in position order, those durable
  // when the call began. Returns the storage error that stopped it, if any.
  virtual Status Replay(std::string_view map_id, LogPosition from_position,
                        const RecordVisitor& visit) = 0;

  // Drops the records at positions <= `upto_position` (the map store holds their effect).
  // Positions are never reused and LastFor keeps answering for the robots of dropped records.
  virtual Status Release(std::string_view map_id, LogPosition upto_position) = 0;

  // Keeps `note` beside the record at `position` (replacing an earlier one): what the pipeline
  // derived for that frame from state a replay cannot rebuild (the map of the moment a scan was
  // registered against), so that a replay after a restart repeats it. Replay delivers it in
  // LogRecord::note; Release drops it with its record. Written without fsync: it survives the
  // process, and a note lost with the machine's power is recomputed by the replay. Engines
  // that keep no notes (KeepsNotes false) ignore it. Errors: INVALID_ARGUMENT for a bad map id
  // or position 0, or the mapped storage error.
  virtual Status PutNote(std::string_view map_id, LogPosition position, std::string_view note);
  virtual bool KeepsNotes() const { return false; }

  // For metrics: by default only the last position (LastPosition).
  virtual StatusOr<LogStats> Stats(std::string_view map_id) {
    StatusOr<LogPosition> last = LastPosition(map_id);
    if (!last.ok()) return last.status();
    return LogStats{0, *last, std::nullopt};
  }

  // True when other processes (nodes of a cluster) append to the same logs: positions this
  // process did not append then appear between its own.
  virtual bool SharedByNodes() const { return false; }
};

// The checks every Append makes before anything else: INVALID_ARGUMENT naming map_id, robot_id
// or seq (see Append).
Status ValidateAppend(std::string_view map_id, const FrameId& frame);

// The checks of PutNote: INVALID_ARGUMENT naming map_id or position.
Status ValidateNote(std::string_view map_id, LogPosition position);

// The rejection of a skipped seq sent late (both implementations word it alike).
std::string SkippedSeqMessage(uint64_t seq, uint64_t last_durable_seq);

// Append and wait for `done` (for tests and tools).
StatusOr<AppendResult> AppendAndWait(ScanLog& log, std::string_view map_id, const FrameId& frame,
                                     std::string bytes);

}  // namespace mapserver::storage
