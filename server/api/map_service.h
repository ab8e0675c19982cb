// gRPC service mapserver.v1.MapService: map queries (regions, costmaps, the change stream,
// exports) on the MapRuntime's live maps. The query functions below are transport-free (proto in,
// proto out) so that the HTTP endpoint can answer the same queries.
//
// Semantics fixed here (the proto leaves room):
// - GetRegion: mapping::ReadRegionPage (region_pages.h) says which cells, merged how, in which
//   order. `types` given: only cells with hit evidence (RegionFilter::hits_only). At most
//   min(max_cells or the limit, limits.max_region_cells, what fits grpc.max_message_bytes) cells
//   per answer; with more, `truncated` and a `next_page_token` (the cursor and a digest of the
//   request, so a token is refused for another box, lod or filter).
// - GetCostmap: a column (i, j) counts the full-resolution cells whose centre lies in the column
//   and has z in [z_min_m, z_max_m]. occupancy = round(100 * max reflectance) of those cells, 255
//   when there is none; dominant_type = the type with the largest summed probabilities over the
//   occupied cells (reflectance >= kOccupiedReflectance), 0 when none is occupied. The grid has
//   ceil(extent / resolution_m) cells per axis from box_map.min_m; it is answered in bands of
//   whole rows of at most limits.max_costmap_cells cells (and what fits the message size).
// - map_version is the map's version (MultiClassMap::version: +1 per committed scan) when the
//   answer was read; a StreamChanges/BlockChange version is a block's last-change version.
// Thread-safety: the service object is shared by all calls; the runtime and the map synchronise.
#pragma once

#include <cstddef>

#include "common/packed_cells.h"
#include "mapserver/v1/map.grpc.pb.h"
#include "server/core/mapping/region_pages.h"
#include "common/status.h"
#include "server/api/auth.h"
#include "server/map_runtime.h"

namespace mapserver::api {

namespace v1 = ::mapserver::v1;

// A cell counts as occupied (costmap dominant type) at this reflectance or above.
inline constexpr float kOccupiedReflectance = 0.5f;
inline constexpr uint32_t kMaxLod = mapping::kMaxRegionLod;
// ExportMap sends the file in chunks of this many bytes (the last may be shorter).
inline constexpr size_t kExportChunkBytes = size_t{1} << 20;
// How often a change stream looks for new versions when no commit was reported [ms].
inline constexpr int kChangePollMs = 100;

// What bounds the answers (config grpc.max_message_bytes, limits.max_region_cells,
// limits.max_costmap_cells).
struct AnswerLimits {
  size_t max_message_bytes = size_t{64} << 20;
  size_t max_region_cells = size_t{1} << 18;
  size_t max_costmap_cells = size_t{1} << 20;
};

// A validated GetRegion request: the first page to read (page.max_cells is the answer's cell
// limit) and the digest its page tokens carry.
struct RegionQuery {
  mapping::RegionPageRequest page;
  uint64_t digest = 0;
};
// INVALID_ARGUMENT naming the field (box_map, lod, filter.*, page_token).
StatusOr<RegionQuery> RegionQueryOf(const MapHandle& map, const v1::GetRegionRequest& request,
                                    const AnswerLimits& limits);
// The page token that continues a query of `digest` at `cursor`.
std::string RegionPageToken(uint64_t digest, const mapping::RegionCursor& cursor);
// The packed record (common/packed_cells.h) of one region cell.
PackedCell PackedCellOf(const mapping::RegionCell& cell);
// Appends the packed 32-byte records (common/packed_cells.h) of `cells` to `out`.
void AppendPackedRegionCells(const std::vector<mapping::RegionCell>& cells, std::string* out);

// Validates `request` (INVALID_ARGUMENT naming the field) and answers it from `map`, bounded by
// `limits`.
Status AnswerGetRegion(const MapHandle& map, const v1::GetRegionRequest& request, const AnswerLimits& limits,
                       v1::GetRegionResponse* response);
Status AnswerGetCostmap(const MapHandle& map, const v1::GetCostmapRequest& request, const AnswerLimits& limits,
                        v1::GetCostmapResponse* response);
// The current content of block `key` of `map` (version read before the cells, so the cells are
// at least that new).
v1::BlockChange ReadBlockChange(const MapHandle& map, const mapping::BlockCoord& key);
// A change of `key` at `version` without its cells (CHANGE_CONTENT_KEYS_ONLY).
v1::BlockChange BlockKeyChange(const mapping::BlockCoord& key, uint64_t version);

// Every method raw: the service parses its requests (raw_calls.h).
using MapServiceBase = v1::MapService::WithRawCallbackMethod_GetRegion<
    v1::MapService::WithRawCallbackMethod_GetCostmap<v1::MapService::WithRawCallbackMethod_StreamChanges<
        v1::MapService::WithRawCallbackMethod_ExportMap<v1::MapService::Service>>>>;

class MapServiceImpl final : public MapServiceBase {
 public:
  // `runtime` and `auth` (null: every call allowed) must outlive the service; answers are
  // bounded by `limits`.
  MapServiceImpl(MapRuntime* runtime, AnswerLimits limits, const Authenticator* auth = nullptr)
      : runtime_(runtime), limits_(limits), auth_(auth) {}

  using MapServiceBase::ExportMap;
  using MapServiceBase::GetCostmap;
  using MapServiceBase::GetRegion;
  using MapServiceBase::StreamChanges;
  grpc::ServerUnaryReactor* GetRegion(grpc::CallbackServerContext* context, const grpc::ByteBuffer* request,
                                      grpc::ByteBuffer* response) override;
  grpc::ServerUnaryReactor* GetCostmap(grpc::CallbackServerContext* context, const grpc::ByteBuffer* request,
                                       grpc::ByteBuffer* response) override;
  // Ends OK when the server shuts down, NOT_FOUND when the map is deleted, CANCELLED when the
  // client cancels.
  grpc::ServerWriteReactor<grpc::ByteBuffer>* StreamChanges(grpc::CallbackServerContext* context,
                                                            const grpc::ByteBuffer* request) override;
  grpc::ServerWriteReactor<grpc::ByteBuffer>* ExportMap(grpc::CallbackServerContext* context,
                                                        const grpc::ByteBuffer* request) override;

 private:
  Status Answer(const grpc::CallbackServerContext& context, const v1::GetRegionRequest& request,
                v1::GetRegionResponse* response) const;
  Status Answer(const grpc::CallbackServerContext& context, const v1::GetCostmapRequest& request,
                v1::GetCostmapResponse* response) const;

  MapRuntime* const runtime_;
  const AnswerLimits limits_;
  const Authenticator* const auth_;
};

}  // namespace mapserver::api
