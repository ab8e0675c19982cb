// Answers for RPCs whose behaviour a later issue implements: each finishes the call with
// UNIMPLEMENTED and a message naming the method, so a client learns the truth instead of an
// empty success. Uses the gRPC callback API; the reactors delete themselves when done.
// Thread-safety: free functions; every reactor belongs to one call.
#pragma once

#include <grpcpp/server_context.h>
#include <grpcpp/support/server_callback.h>

#include <string>
#include <string_view>

#include "server/api/grpc_status.h"
#include "common/status.h"

namespace mapserver::api {

// UNIMPLEMENTED: "<method> is not implemented yet", `method` as "package.Service/Method".
Status NotImplementedYet(std::string_view method);

// For a unary RPC: the finished default reactor of `context`.
grpc::ServerUnaryReactor* FinishUnaryNotImplemented(grpc::CallbackServerContext* context,
                                                    std::string_view method);

namespace internal {

template <typename Response>
class FinishedWriteReactor final : public grpc::ServerWriteReactor<Response> {
 public:
  explicit FinishedWriteReactor(const grpc::Status& status) { this->Finish(status); }
  void OnDone() override { delete this; }
};

template <typename Request, typename Response>
class FinishedBidiReactor final : public grpc::ServerBidiReactor<Request, Response> {
 public:
  explicit FinishedBidiReactor(const grpc::Status& status) { this->Finish(status); }
  void OnDone() override { delete this; }
};

}  // namespace internal

// For a server-streaming RPC: a reactor that finishes at once, writing nothing.
template <typename Response>
grpc::ServerWriteReactor<Response>* FinishWriteNotImplemented(std::string_view method) {
  return new internal::FinishedWriteReactor<Response>(ToGrpcStatus(NotImplementedYet(method)));
}

// For a bidirectional-streaming RPC: a reactor that finishes at once, reading nothing.
template <typename Request, typename Response>
grpc::ServerBidiReactor<Request, Response>* FinishBidiNotImplemented(std::string_view method) {
  return new internal::FinishedBidiReactor<Request, Response>(
      ToGrpcStatus(NotImplementedYet(method)));
}

}  // namespace mapserver::api
