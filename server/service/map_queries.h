// Map queries shared by gRPC MapService and the HTTP API: regions, costmaps and block contents,
// answered from a live map. Transport-free: the requests and answers are the API's protobuf
// messages (values, no gRPC), the reads those of server/core/mapping.
//
// Semantics fixed here (the proto leaves room), the same on every transport:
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
// Thread-safety: pure functions of the map; the map synchronises.
#pragma once

#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

#include "common/packed_cells.h"
#include "common/status.h"
#include "mapserver/v1/admin.pb.h"
#include "mapserver/v1/map.pb.h"
#include "server/core/mapping/region_pages.h"
#include "server/map_runtime.h"

namespace mapserver::service {

namespace v1 = ::mapserver::v1;

// A cell counts as occupied (costmap dominant type) at this reflectance or above.
inline constexpr float kOccupiedReflectance = 0.5f;
inline constexpr uint32_t kMaxLod = mapping::kMaxRegionLod;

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

// The API form of a map's settings and state (map_version read now).
v1::MapInfo MapInfoOf(const MapHandle& map);

}  // namespace mapserver::service
