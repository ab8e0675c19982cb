// gRPC calls with raw bytes as the messages, for tests that send what no generated stub would
// (garbage, invalid UTF-8, messages of another type) and look at the status the server ends
// the call with.
#pragma once

#include <grpcpp/grpcpp.h>

#include <chrono>
#include <memory>
#include <string>
#include <vector>

namespace mapserver::integration {

// A deadline `timeout` from now and, when `token` is not empty, its bearer header.
void PrepareContext(grpc::ClientContext* context, const std::string& token, std::chrono::seconds timeout);

struct RawReply {
  grpc::Status status;
  std::string bytes;  // the answer's bytes, when the status is OK
};

// A unary call of `method` ("/package.Service/Method") with `request` as its bytes. `context`
// carries the deadline (which ends a call the server does not answer) and metadata.
RawReply RawUnaryCall(const std::shared_ptr<grpc::Channel>& channel, const std::string& method,
                      const std::string& request, grpc::ClientContext* context);

// A streaming call of `method` that writes `messages` (stopping at the first write that fails),
// half-closes, reads every answer and returns the status the call ends with.
grpc::Status RawStreamCall(const std::shared_ptr<grpc::Channel>& channel, const std::string& method,
                           const std::vector<std::string>& messages, grpc::ClientContext* context);

}  // namespace mapserver::integration
