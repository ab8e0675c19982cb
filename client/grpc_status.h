// The one mapping from `grpc::Status` to our `mapserver::Status` on the client side.
// Thread-safety: pure function.
#pragma once

#include <grpcpp/support/status.h>

#include "common/status.h"

namespace mapserver::client {

// Same code (our codes mirror the canonical gRPC codes) and message; a code gRPC does not
// define becomes UNKNOWN.
Status FromGrpcStatus(const grpc::Status& status);

}  // namespace mapserver::client
