#include "server/api/unimplemented.h"

namespace mapserver::api {

Status NotImplementedYet(std::string_view method) {
  return UnimplementedError(std::string(method) + " is not implemented yet");
}

grpc::ServerUnaryReactor* FinishUnaryNotImplemented(grpc::CallbackServerContext* context,
                                                    std::string_view method) {
  grpc::ServerUnaryReactor* reactor = context->DefaultReactor();
  reactor->Finish(ToGrpcStatus(NotImplementedYet(method)));
  return reactor;
}

}  // namespace mapserver::api
