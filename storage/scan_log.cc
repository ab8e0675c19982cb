#include "storage/scan_log.h"

#include <future>

namespace mapserver::storage {

Status ValidateAppend(std::string_view map_id, const FrameId& frame) {
  MAPSERVER_RETURN_IF_ERROR(ValidateId("map_id", map_id));
  MAPSERVER_RETURN_IF_ERROR(ValidateId("robot_id", frame.robot_id));
  if (frame.seq == 0) return InvalidArgumentError("seq: must be >= 1");
  return Status::Ok();
}

Status ValidateNote(std::string_view map_id, LogPosition position) {
  MAPSERVER_RETURN_IF_ERROR(ValidateId("map_id", map_id));
  if (position == 0) return InvalidArgumentError("position: 0 is no record");
  return Status::Ok();
}

Status ScanLog::PutNote(std::string_view map_id, LogPosition position, std::string_view note) {
  (void)note;
  return ValidateNote(map_id, position);
}

std::string SkippedSeqMessage(uint64_t seq, uint64_t last_durable_seq) {
  return "seq: " + std::to_string(seq) + " was skipped (never stored) and is below the robot's last durable seq " +
         std::to_string(last_durable_seq) + "; seqs must increase: send the frame again with a seq above it";
}

StatusOr<AppendResult> AppendAndWait(ScanLog& log, std::string_view map_id, const FrameId& frame,
                                     std::string bytes) {
  std::promise<StatusOr<AppendResult>> promise;
  std::future<StatusOr<AppendResult>> result = promise.get_future();
  log.Append(map_id, frame, std::move(bytes),
             [&promise](StatusOr<AppendResult> r) { promise.set_value(std::move(r)); });
  return result.get();
}

}  // namespace mapserver::storage
