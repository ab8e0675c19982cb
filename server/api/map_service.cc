#include "server/api/map_service.h"

#include <algorithm>
#include <string>
#include <utility>

#include "server/api/grpc_status.h"
#include "server/api/unimplemented.h"
#include "server/api/write_reactor.h"
#include "server/core/mapping/export.h"
#include "server/service/change_feed.h"

namespace mapserver::api {
namespace {

// --- Streaming: a writer thread per call ---

// The catch-up and then the live part of a change stream (see map.proto BlockChange).
Status StreamBlockChanges(service::ChangeFeed feed, service::ChangeContent content,
                          WorkerWriteReactor<v1::BlockChange>& writer) {
  while (true) {
    for (const auto& [coord, version] : feed.TakeChanges()) {
      const v1::BlockChange change = content == service::ChangeContent::kCells ? service::ReadBlockChange(*feed.map(), coord)
                                                                                 : service::BlockKeyChange(coord, version);
      if (!writer.Write(change)) return Status::Ok();
    }
    if (Status ended = feed.Ended(); !ended.ok()) {
      return ended.code() == StatusCode::kCancelled ? Status::Ok() : ended;  // a shutdown ends it cleanly
    }
    if (writer.cancelled()) return Status::Ok();
    feed.WaitForChange(std::chrono::milliseconds(kChangePollMs));
  }
}

StatusOr<service::ChangeContent> ChangeContentFromProto(v1::ChangeContent content) {
  switch (content) {
    case v1::CHANGE_CONTENT_UNSPECIFIED:
    case v1::CHANGE_CONTENT_CELLS:
      return service::ChangeContent::kCells;
    case v1::CHANGE_CONTENT_KEYS_ONLY:
      return service::ChangeContent::kKeysOnly;
    default:
      break;
  }
  return InvalidArgumentError("content: one of CHANGE_CONTENT_CELLS, CHANGE_CONTENT_KEYS_ONLY (got " +
                              std::to_string(static_cast<int>(content)) + ")");
}

StatusOr<mapping::ExportFormat> ExportFormatFromProto(v1::ExportFormat format) {
  switch (format) {
    case v1::EXPORT_FORMAT_OCTOMAP_BT:
      return mapping::ExportFormat::kOctomapBt;
    case v1::EXPORT_FORMAT_OCTOMAP_OT:
      return mapping::ExportFormat::kOctomapOt;
    case v1::EXPORT_FORMAT_PLY:
      return mapping::ExportFormat::kPly;
    default:
      break;
  }
  return InvalidArgumentError("format: required, one of EXPORT_FORMAT_OCTOMAP_BT, "
                              "EXPORT_FORMAT_OCTOMAP_OT, EXPORT_FORMAT_PLY (got " +
                              std::to_string(static_cast<int>(format)) + ")");
}

Status StreamExport(const std::shared_ptr<MapHandle>& map, mapping::ExportFormat format,
                    WorkerWriteReactor<v1::ExportChunk>& writer) {
  const uint64_t version = map->map().version();
  auto bytes = mapping::ExportMapToBytes(map->map(), format);
  if (!bytes.ok()) return bytes.status();
  size_t offset = 0;
  do {
    v1::ExportChunk chunk;
    const size_t size = std::min(kExportChunkBytes, bytes->size() - offset);
    chunk.set_data(bytes->substr(offset, size));
    chunk.set_map_version(version);
    if (!writer.Write(chunk)) return Status::Ok();
    offset += size;
  } while (offset < bytes->size());
  return Status::Ok();
}

}  // namespace

Status MapServiceImpl::Answer(const grpc::CallbackServerContext& context, const v1::GetRegionRequest& request,
                              v1::GetRegionResponse* response) const {
  MAPSERVER_RETURN_IF_ERROR(CheckCall(auth_, context, Access::kRead, request.map_id()));
  auto map = runtime_->FindMap(request.map_id());
  if (!map.ok()) return map.status();
  return AnswerGetRegion(**map, request, limits_, response);
}

Status MapServiceImpl::Answer(const grpc::CallbackServerContext& context, const v1::GetCostmapRequest& request,
                              v1::GetCostmapResponse* response) const {
  MAPSERVER_RETURN_IF_ERROR(CheckCall(auth_, context, Access::kRead, request.map_id()));
  auto map = runtime_->FindMap(request.map_id());
  if (!map.ok()) return map.status();
  return AnswerGetCostmap(**map, request, limits_, response);
}

grpc::ServerUnaryReactor* MapServiceImpl::GetRegion(grpc::CallbackServerContext* context,
                                                    const grpc::ByteBuffer* request, grpc::ByteBuffer* response) {
  return AnswerUnaryCall<v1::GetRegionRequest, v1::GetRegionResponse>(
      context, request, response,
      [&](const v1::GetRegionRequest& r, v1::GetRegionResponse* out) { return Answer(*context, r, out); });
}

grpc::ServerUnaryReactor* MapServiceImpl::GetCostmap(grpc::CallbackServerContext* context,
                                                     const grpc::ByteBuffer* request, grpc::ByteBuffer* response) {
  return AnswerUnaryCall<v1::GetCostmapRequest, v1::GetCostmapResponse>(
      context, request, response,
      [&](const v1::GetCostmapRequest& r, v1::GetCostmapResponse* out) { return Answer(*context, r, out); });
}

grpc::ServerWriteReactor<grpc::ByteBuffer>* MapServiceImpl::StreamChanges(grpc::CallbackServerContext* context,
                                                                          const grpc::ByteBuffer* request_bytes) {
  auto request = ParseStreamRequest<v1::StreamChangesRequest>(request_bytes);
  if (!request.ok()) return FinishedWriter(request.status());
  if (Status allowed = CheckCall(auth_, *context, Access::kRead, request->map_id()); !allowed.ok()) {
    return FinishedWriter(allowed);
  }
  auto map = runtime_->FindMap(request->map_id());
  if (!map.ok()) return FinishedWriter(map.status());
  auto content = ChangeContentFromProto(request->content());
  if (!content.ok()) return FinishedWriter(content.status());
  return new WorkerWriteReactor<v1::BlockChange>(
      [feed = service::ChangeFeed(*map, *runtime_, request->since_version()),
       content = *content](WorkerWriteReactor<v1::BlockChange>& writer) {
        return StreamBlockChanges(feed, content, writer);
      });
}

grpc::ServerWriteReactor<grpc::ByteBuffer>* MapServiceImpl::ExportMap(grpc::CallbackServerContext* context,
                                                                      const grpc::ByteBuffer* request_bytes) {
  auto request = ParseStreamRequest<v1::ExportMapRequest>(request_bytes);
  if (!request.ok()) return FinishedWriter(request.status());
  if (Status allowed = CheckCall(auth_, *context, Access::kRead, request->map_id()); !allowed.ok()) {
    return FinishedWriter(allowed);
  }
  auto map = runtime_->FindMap(request->map_id());
  if (!map.ok()) return FinishedWriter(map.status());
  auto format = ExportFormatFromProto(request->format());
  if (!format.ok()) return FinishedWriter(format.status());
  return new WorkerWriteReactor<v1::ExportChunk>(
      [handle = *map, f = *format](WorkerWriteReactor<v1::ExportChunk>& writer) {
        return StreamExport(handle, f, writer);
      });
}

}  // namespace mapserver::api
