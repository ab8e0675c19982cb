#include "server/api/raw_calls.h"

#include <grpcpp/impl/codegen/proto_utils.h>
#include <grpcpp/support/proto_buffer_reader.h>
#include <grpcpp/support/proto_buffer_writer.h>

#include <string>

namespace mapserver::api {

bool ParseMessage(const grpc::ByteBuffer& bytes, google::protobuf::Message* message) {
  message->Clear();
  grpc::ByteBuffer shared(bytes);  // shares the slices, no copy of the bytes
  grpc::ProtoBufferReader reader(&shared);
  if (!reader.status().ok()) return false;
  return message->ParseFromZeroCopyStream(&reader);
}

Status SerializeMessage(const google::protobuf::Message& message, grpc::ByteBuffer* bytes) {
  bool own_buffer = false;
  const grpc::Status status =
      grpc::GenericSerialize<grpc::ProtoBufferWriter, google::protobuf::Message>(message, bytes, &own_buffer);
  if (status.ok()) return Status::Ok();
  return Status(StatusCode::kInternal, "response: cannot encode " + message.GetTypeName() + ": " + status.error_message());
}

Status NotAMessageError(std::string_view field, const google::protobuf::Message& message) {
  return InvalidArgumentError(std::string(field) + ": the bytes are not a " + message.GetTypeName() +
                              " (protobuf parse failed)");
}

}  // namespace mapserver::api
