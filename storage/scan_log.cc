#include "storage/scan_log.h"

#include <future>

namespace mapserver::storage {

Status ValidateAppend(std::string_view map_id, const FrameId& frame) {
  MAPSERVER_RETURN_IF_ERROR(ValidateId("map_id", map_id));
  MAPSERVER_RETURN_IF_ERROR(ValidateId("robot_id", frame.robot_id));
  if (frame.seq == 0) return InvalidArgumentError("seq: must be >= 1");
  return Status::Ok();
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
