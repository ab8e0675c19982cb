#include "client/grpc_status.h"

namespace mapserver::client {

Status FromGrpcStatus(const grpc::Status& status) {
  if (status.ok()) return Status::Ok();
  const int code = static_cast<int>(status.error_code());
  // The two enums share the canonical numbering 0..16 (see common/status.h).
  if (code <= static_cast<int>(StatusCode::kOk) ||
      code > static_cast<int>(StatusCode::kUnauthenticated)) {
    return {StatusCode::kUnknown, status.error_message()};
  }
  return {static_cast<StatusCode>(code), status.error_message()};
}

}  // namespace mapserver::client
