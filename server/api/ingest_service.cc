#include "server/api/ingest_service.h"

#include <string>

#include "server/api/unimplemented.h"

namespace mapserver::api {
namespace {

std::string Method(const char* name) {
  return std::string(v1::IngestService::service_full_name()) + "/" + name;
}

}  // namespace

grpc::ServerBidiReactor<v1::IngestRequest, v1::IngestResponse>* IngestServiceImpl::Ingest(
    grpc::CallbackServerContext* /*context*/) {
  return FinishBidiNotImplemented<v1::IngestRequest, v1::IngestResponse>(Method("Ingest"));
}

}  // namespace mapserver::api
