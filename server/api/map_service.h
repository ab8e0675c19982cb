// gRPC service mapserver.v1.MapService: map queries (regions, costmaps, the change stream,
// exports) on the MapRuntime's live maps. The query functions below are transport-free (proto in,
// proto out) so that the HTTP endpoint can answer the same queries.
//
// Semantics fixed here (the proto leaves room):
// - GetRegion: a cell is returned when its centre lies in `box_map` (corners included) and it
//   passes the filter (reflectance >= min_reflectance, most likely type in `types`). At lod k > 0
//   the passing cells are grouped by (i, j, k) >> k, i.e. 2^k cells per axis; a group becomes one
//   cell at the group's centre with the maximum reflectance, the latest break scan and the sum
//   of the type probabilities, renormalised to 1. Cells come in (z, y, x) index order; with more
//   than `max_cells` (0: as many as fit into grpc.max_message_bytes) the first ones are returned
//   and `truncated` is set.
// - GetCostmap: a column (i, j) counts the full-resolution cells whose centre lies in the column
//   and has z in [z_min_m, z_max_m]. occupancy = round(100 * max reflectance) of those cells, 255
//   when there is none; dominant_type = the type with the largest summed probabilities over the
//   occupied cells (reflectance >= kOccupiedReflectance), 0 when none is occupied. The grid has
//   ceil(extent / resolution_m) cells per axis from box_map.min_m.
// - map_version is the map's version (MultiClassMap::version: +1 per committed scan) when the
//   answer was read; a StreamChanges/BlockChange version is a block's last-change version.
// Thread-safety: the service object is shared by all calls; the runtime and the map synchronise.
#pragma once

#include <cstddef>

#include "mapserver/v1/map.grpc.pb.h"
#include "server/core/status.h"
#include "server/api/auth.h"
#include "server/map_runtime.h"

namespace mapserver::api {

namespace v1 = ::mapserver::v1;

// A cell counts as occupied (costmap dominant type) at this reflectance or above.
inline constexpr float kOccupiedReflectance = 0.5f;
inline constexpr uint32_t kMaxLod = 8;
// ExportMap sends the file in chunks of this many bytes (the last may be shorter).
inline constexpr size_t kExportChunkBytes = size_t{1} << 20;
// How often a change stream looks for new versions when no commit was reported [ms].
inline constexpr int kChangePollMs = 100;

// Validates `request` (INVALID_ARGUMENT naming the field) and answers it from `map`;
// `max_message_bytes` bounds the answer.
Status AnswerGetRegion(const MapHandle& map, const v1::GetRegionRequest& request,
                       size_t max_message_bytes, v1::GetRegionResponse* response);
Status AnswerGetCostmap(const MapHandle& map, const v1::GetCostmapRequest& request,
                        size_t max_message_bytes, v1::GetCostmapResponse* response);
// The current content of block `key` of `map` (version read before the cells, so the cells are
// at least that new).
v1::BlockChange ReadBlockChange(const MapHandle& map, const mapping::BlockCoord& key);

class MapServiceImpl final : public v1::MapService::CallbackService {
 public:
  // `runtime` must outlive the service; answers are bounded by `max_message_bytes`.
  // `runtime` and `auth` (null: every call allowed) must outlive the service.
  MapServiceImpl(MapRuntime* runtime, size_t max_message_bytes, const Authenticator* auth = nullptr)
      : runtime_(runtime), max_message_bytes_(max_message_bytes), auth_(auth) {}

  grpc::ServerUnaryReactor* GetRegion(grpc::CallbackServerContext* context,
                                      const v1::GetRegionRequest* request,
                                      v1::GetRegionResponse* response) override;
  grpc::ServerUnaryReactor* GetCostmap(grpc::CallbackServerContext* context,
                                       const v1::GetCostmapRequest* request,
                                       v1::GetCostmapResponse* response) override;
  // Ends OK when the server shuts down, NOT_FOUND when the map is deleted, CANCELLED when the
  // client cancels.
  grpc::ServerWriteReactor<v1::BlockChange>* StreamChanges(
      grpc::CallbackServerContext* context, const v1::StreamChangesRequest* request) override;
  grpc::ServerWriteReactor<v1::ExportChunk>* ExportMap(
      grpc::CallbackServerContext* context, const v1::ExportMapRequest* request) override;

 private:
  MapRuntime* const runtime_;
  const size_t max_message_bytes_;
  const Authenticator* const auth_;
};

}  // namespace mapserver::api
