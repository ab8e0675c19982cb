// The one mapping between our `mapserver::Status` and `grpc::Status` on the server side.
// Thread-safety: pure functions.
#pragma once

#include <grpcpp/support/status.h>

#include "common/status.h"

namespace mapserver::api {

// Same code (the codes of `StatusCode` mirror the canonical gRPC codes) and same message.
grpc::Status ToGrpcStatus(const Status& status);

}  // namespace mapserver::api
