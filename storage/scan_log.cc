#include "storage/scan_log.h"

#include <future>

namespace mapserver::storage {

StatusOr<AppendResult> AppendAndWait(ScanLog& log, std::string_view map_id, const FrameId& frame,
                                     std::string bytes) {
  std::promise<StatusOr<AppendResult>> promise;
  std::future<StatusOr<AppendResult>> result = promise.get_future();
  log.Append(map_id, frame, std::move(bytes),
             [&promise](StatusOr<AppendResult> r) { promise.set_value(std::move(r)); });
  return result.get();
}

}  // namespace mapserver::storage
