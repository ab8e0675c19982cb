#include "tests/integration/raw_grpc.h"

#include <grpcpp/generic/generic_stub.h>

#include <condition_variable>
#include <mutex>
#include <utility>

namespace mapserver::integration {

void PrepareContext(grpc::ClientContext* context, const std::string& token, std::chrono::seconds timeout) {
  context->set_deadline(std::chrono::system_clock::now() + timeout);
  if (!token.empty()) context->AddMetadata("authorization", "Bearer " + token);
}

RawReply RawUnaryCall(const std::shared_ptr<grpc::Channel>& channel, const std::string& method,
                      const std::string& request, grpc::ClientContext* context) {
  grpc::GenericStub generic(channel);
  grpc::Slice slice(request);
  grpc::ByteBuffer request_bytes(&slice, 1);
  grpc::ByteBuffer response;
  std::mutex mutex;
  std::condition_variable cv;
  bool done = false;
  RawReply reply;
  generic.UnaryCall(context, method, grpc::StubOptions(), &request_bytes, &response, [&](grpc::Status s) {
    std::lock_guard lock(mutex);
    reply.status = std::move(s);
    done = true;
    cv.notify_all();
  });
  {
    std::unique_lock lock(mutex);
    cv.wait(lock, [&] { return done; });  // the context's deadline ends the call
  }
  std::vector<grpc::Slice> slices;
  if (reply.status.ok() && response.Dump(&slices).ok()) {
    for (const grpc::Slice& s : slices) reply.bytes.append(reinterpret_cast<const char*>(s.begin()), s.size());
  }
  return reply;
}

grpc::Status RawStreamCall(const std::shared_ptr<grpc::Channel>& channel, const std::string& method,
                           const std::vector<std::string>& messages, grpc::ClientContext* context) {
  grpc::GenericStub generic(channel);
  grpc::CompletionQueue cq;
  void* tag = nullptr;
  bool ok = false;
  auto call = generic.PrepareCall(context, method, &cq);
  call->StartCall(reinterpret_cast<void*>(1));
  cq.Next(&tag, &ok);
  for (const std::string& message : messages) {
    grpc::Slice slice(message);
    grpc::ByteBuffer bytes(&slice, 1);
    call->Write(bytes, reinterpret_cast<void*>(2));
    if (!cq.Next(&tag, &ok) || !ok) break;
  }
  call->WritesDone(reinterpret_cast<void*>(3));
  cq.Next(&tag, &ok);
  grpc::ByteBuffer response;
  while (true) {  // drain the answers, if any
    call->Read(&response, reinterpret_cast<void*>(4));
    if (!cq.Next(&tag, &ok) || !ok) break;
  }
  grpc::Status status;
  call->Finish(&status, reinterpret_cast<void*>(5));
  cq.Next(&tag, &ok);
  cq.Shutdown();
  while (cq.Next(&tag, &ok)) {
  }
  return status;
}

}  // namespace mapserver::integration
