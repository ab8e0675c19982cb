// gRPC methods that parse their own request bytes. gRPC 1.51 answers a request that does not
// parse with UNIMPLEMENTED and an empty message in its callback handlers, and ends a sync
// streaming call with OK when a message does not parse; every method of ours is therefore
// registered raw (the generated WithRawCallbackMethod_* templates; the ingest stream as a
// ByteBuffer stream) and parses here, so that such bytes get INVALID_ARGUMENT naming the
// message type. Encoding stays protobuf's; this adds no copy of the message bytes.
// Thread-safety: pure functions; a reactor belongs to one call.
#pragma once

#include <google/protobuf/message.h>
#include <grpcpp/server_context.h>
#include <grpcpp/support/byte_buffer.h>
#include <grpcpp/support/server_callback.h>

#include <string_view>
#include <utility>

#include "server/api/grpc_status.h"
#include "common/status.h"

namespace mapserver::api {

// Parses `bytes` into `message` (cleared first); false when they are not one.
bool ParseMessage(const grpc::ByteBuffer& bytes, google::protobuf::Message* message);
// `message`'s wire bytes (INTERNAL when protobuf cannot encode it, e.g. over 2 GiB).
Status SerializeMessage(const google::protobuf::Message& message, grpc::ByteBuffer* bytes);
// INVALID_ARGUMENT "<field>: the bytes are not a <full name of message's type> (...)".
Status NotAMessageError(std::string_view field, const google::protobuf::Message& message);

// A unary call: parses the request, calls `answer(const Request&, Response*) -> Status`,
// encodes the response when the answer is OK, and finishes the call with the answer's status.
template <typename Request, typename Response, typename Answer>
grpc::ServerUnaryReactor* AnswerUnaryCall(grpc::CallbackServerContext* context, const grpc::ByteBuffer* request_bytes,
                                          grpc::ByteBuffer* response_bytes, Answer&& answer) {
  Request request;
  Response response;
  Status status = ParseMessage(*request_bytes, &request) ? std::forward<Answer>(answer)(request, &response)
                                                         : NotAMessageError("request", request);
  if (status.ok()) status = SerializeMessage(response, response_bytes);
  grpc::ServerUnaryReactor* reactor = context->DefaultReactor();
  reactor->Finish(ToGrpcStatus(status));
  return reactor;
}

// The request of a server-streaming call, or INVALID_ARGUMENT naming its type.
template <typename Request>
StatusOr<Request> ParseStreamRequest(const grpc::ByteBuffer* request_bytes) {
  Request request;
  if (!ParseMessage(*request_bytes, &request)) return NotAMessageError("request", request);
  return request;
}

}  // namespace mapserver::api
