#include "server/service/map_queries.h"

#include <algorithm>
#include <array>
#include <bit>
#include <cmath>
#include <limits>
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "common/packed_cells.h"
#include "server/core/mapping/keys.h"

namespace mapserver::service {
namespace {

// Room for a response's fields besides its bulk bytes.
constexpr size_t kResponseOverheadBytes = 4096;

std::string Number(double value) {
  std::string text = std::to_string(value);
  while (text.size() > 1 && text.back() == '0') text.pop_back();
  if (!text.empty() && text.back() == '.') text.pop_back();
  return text;
}

// --- Boxes ---

// INVALID_ARGUMENT "<field>.max_m.<axis>: must exceed min_m.<axis> ..." and the like.
Status ValidateAxis(const std::string& field, const char* axis, double min, double max) {
  if (!std::isfinite(min)) return InvalidArgumentError(field + ".min_m." + axis + ": must be finite");
  if (!std::isfinite(max)) return InvalidArgumentError(field + ".max_m." + axis + ": must be finite");
  if (!(max > min)) {
    return InvalidArgumentError(field + ".max_m." + axis + ": must exceed min_m." + axis + " (got " +
                                Number(max) + " <= " + Number(min) + ")");
  }
  return Status::Ok();
}

Status ValidateBox3(const std::string& field, bool present, const v1::Box3& box) {
  if (!present) return InvalidArgumentError(field + ": required");
  MAPSERVER_RETURN_IF_ERROR(ValidateAxis(field, "x", box.min_m().x(), box.max_m().x()));
  MAPSERVER_RETURN_IF_ERROR(ValidateAxis(field, "y", box.min_m().y(), box.max_m().y()));
  return ValidateAxis(field, "z", box.min_m().z(), box.max_m().z());
}

Status ValidateBox2(const std::string& field, bool present, const v1::Box2& box) {
  if (!present) return InvalidArgumentError(field + ": required");
  MAPSERVER_RETURN_IF_ERROR(ValidateAxis(field, "x", box.min_m().x(), box.max_m().x()));
  return ValidateAxis(field, "y", box.min_m().y(), box.max_m().y());
}

// The map holds no cell outside the block key range; clamping keeps cell indices in int32.
// --- Page tokens: a kind tag, the digest of the request they continue, the cursor. ---

constexpr char kRegionTokenTag[] = "R1";
constexpr char kCostmapTokenTag[] = "C1";
constexpr size_t kRegionTokenBytes = 2 + 8 + 12 + 4;
constexpr size_t kCostmapTokenBytes = 2 + 8 + 4;

void AppendU64(uint64_t value, std::string* out) {
  for (int i = 0; i < 8; ++i) out->push_back(static_cast<char>((value >> (8 * i)) & 0xffu));
}
void AppendU32(uint32_t value, std::string* out) {
  for (int i = 0; i < 4; ++i) out->push_back(static_cast<char>((value >> (8 * i)) & 0xffu));
}
uint64_t ReadU64(std::string_view in, size_t at) {
  uint64_t value = 0;
  for (size_t i = 0; i < 8; ++i) value |= static_cast<uint64_t>(static_cast<unsigned char>(in[at + i])) << (8 * i);
  return value;
}
uint32_t ReadU32(std::string_view in, size_t at) {
  uint32_t value = 0;
  for (size_t i = 0; i < 4; ++i) value |= static_cast<uint32_t>(static_cast<unsigned char>(in[at + i])) << (8 * i);
  return value;
}

// FNV-1a, 64 bit, over what a page token must not outlive: enough to tell a token of another
// request from one of this one (a token carries no authority, it only says where to continue).
class Digest {
 public:
  void Add(std::string_view bytes) {
    AddBytes(bytes);
    Add64(bytes.size());
  }
  void Add64(uint64_t value) {
    std::string bytes;
    AppendU64(value, &bytes);
    AddBytes(bytes);
  }
  void AddDouble(double value) { Add64(std::bit_cast<uint64_t>(value)); }
  uint64_t value() const { return hash_; }

 private:
  void AddBytes(std::string_view bytes) {
    for (char c : bytes) {
      hash_ ^= static_cast<unsigned char>(c);
      hash_ *= 1099511628211ull;
    }
  }
  uint64_t hash_ = 14695981039346656037ull;
};

Status TokenMismatch() {
  return InvalidArgumentError("page_token: belongs to another request (map_id, the box, lod and the filter must stay "
                              "those of the request that returned it)");
}

uint64_t RegionDigest(const v1::GetRegionRequest& r) {
  Digest d;
  d.Add(kRegionTokenTag);
  d.Add(r.map_id());
  for (const v1::Vector3& v : {r.box_map().min_m(), r.box_map().max_m()}) {
    d.AddDouble(v.x());
    d.AddDouble(v.y());
    d.AddDouble(v.z());
  }
  d.Add64(r.lod());
  d.Add64(std::bit_cast<uint32_t>(r.filter().min_reflectance()));
  d.Add64(static_cast<uint64_t>(r.filter().types_size()));
  for (int t : r.filter().types()) d.Add64(static_cast<uint64_t>(t));
  return d.value();
}

StatusOr<mapping::RegionCursor> DecodeRegionToken(std::string_view token, uint64_t digest) {
  if (token.size() != kRegionTokenBytes || token.substr(0, 2) != kRegionTokenTag) {
    return InvalidArgumentError("page_token: not a region page token of this server");
  }
  if (ReadU64(token, 2) != digest) return TokenMismatch();
  mapping::RegionCursor cursor;
  cursor.unit.x = static_cast<int32_t>(ReadU32(token, 10));
  cursor.unit.y = static_cast<int32_t>(ReadU32(token, 14));
  cursor.unit.z = static_cast<int32_t>(ReadU32(token, 18));
  cursor.skip = ReadU32(token, 22);
  return cursor;
}

uint64_t CostmapDigest(const v1::GetCostmapRequest& r) {
  Digest d;
  d.Add(kCostmapTokenTag);
  d.Add(r.map_id());
  d.AddDouble(r.box_map().min_m().x());
  d.AddDouble(r.box_map().min_m().y());
  d.AddDouble(r.box_map().max_m().x());
  d.AddDouble(r.box_map().max_m().y());
  d.AddDouble(r.z_min_m());
  d.AddDouble(r.z_max_m());
  d.AddDouble(r.resolution_m());
  return d.value();
}

std::string CostmapPageToken(uint64_t digest, uint32_t first_row) {
  std::string token = kCostmapTokenTag;
  AppendU64(digest, &token);
  AppendU32(first_row, &token);
  return token;
}

StatusOr<uint32_t> DecodeCostmapToken(std::string_view token, uint64_t digest) {
  if (token.size() != kCostmapTokenBytes || token.substr(0, 2) != kCostmapTokenTag) {
    return InvalidArgumentError("page_token: not a costmap page token of this server");
  }
  if (ReadU64(token, 2) != digest) return TokenMismatch();
  return ReadU32(token, 10);
}


StatusOr<mapping::RegionFilter> FilterFromProto(const v1::RegionFilter& filter) {
  mapping::RegionFilter out;
  const float min_reflectance = filter.min_reflectance();
  if (!std::isfinite(min_reflectance) || min_reflectance < 0.f || min_reflectance > 1.f) {
    return InvalidArgumentError("filter.min_reflectance: must lie in [0, 1], got " +
                                Number(static_cast<double>(min_reflectance)));
  }
  out.min_reflectance = min_reflectance;
  if (filter.types_size() == 0) return out;
  // A type filter speaks of cells with hits: free space has no dynamic type (map.proto).
  out.hits_only = true;
  out.type_mask = 0;
  for (int i = 0; i < filter.types_size(); ++i) {
    const int type = filter.types(i);
    if (type < v1::DYNAMIC_TYPE_STATIC || type > v1::DYNAMIC_TYPE_MOVING) {
      return InvalidArgumentError("filter.types[" + std::to_string(i) +
                                  "]: must be DYNAMIC_TYPE_STATIC, DYNAMIC_TYPE_MOVABLE or "
                                  "DYNAMIC_TYPE_MOVING, got " + std::to_string(type));
    }
    // Proto numbers are the core's DynamicType + 1.
    out.type_mask = static_cast<uint8_t>(out.type_mask | (1u << (type - 1)));
  }
  return out;
}

// --- Costmap ---

struct Column {
  float max_reflectance = -1.f;  // < 0: no cell
  std::array<double, 3> occupied_type_sums{};
  bool occupied = false;
};

uint8_t OccupancyPercent(const Column& column) {
  if (column.max_reflectance < 0.f) return 255;
  const long percent = std::lround(100.0 * static_cast<double>(column.max_reflectance));
  return static_cast<uint8_t>(std::clamp(percent, 0L, 100L));
}

uint8_t DominantType(const Column& column) {
  if (!column.occupied) return v1::DYNAMIC_TYPE_UNSPECIFIED;
  const auto& sums = column.occupied_type_sums;
  const auto best = std::max_element(sums.begin(), sums.end()) - sums.begin();
  return static_cast<uint8_t>(v1::DYNAMIC_TYPE_STATIC + best);
}

// Cells per axis of a grid over [min, max) at `resolution_m`.
double GridCells(double min, double max, double resolution_m) {
  return std::ceil((max - min) / resolution_m - 1e-9);
}

}  // namespace

std::string RegionPageToken(uint64_t digest, const mapping::RegionCursor& cursor) {
  std::string token = kRegionTokenTag;
  AppendU64(digest, &token);
  AppendU32(static_cast<uint32_t>(cursor.unit.x), &token);
  AppendU32(static_cast<uint32_t>(cursor.unit.y), &token);
  AppendU32(static_cast<uint32_t>(cursor.unit.z), &token);
  AppendU32(cursor.skip, &token);
  return token;
}

PackedCell PackedCellOf(const mapping::RegionCell& c) {
  PackedCell cell;
  cell.center_x_m = c.center_m.x();
  cell.center_y_m = c.center_m.y();
  cell.center_z_m = c.center_m.z();
  cell.reflectance = c.reflectance;
  cell.p_static = c.types.p_static;
  cell.p_movable = c.types.p_movable;
  cell.p_moving = c.types.p_moving;
  cell.last_break_scan = c.last_break_scan;
  return cell;
}

void AppendPackedRegionCells(const std::vector<mapping::RegionCell>& cells, std::string* out) {
  out->reserve(out->size() + cells.size() * kPackedCellBytes);
  for (const mapping::RegionCell& cell : cells) AppendPackedCell(PackedCellOf(cell), out);
}

StatusOr<RegionQuery> RegionQueryOf(const MapHandle& map, const v1::GetRegionRequest& request,
                                    const AnswerLimits& limits) {
  MAPSERVER_RETURN_IF_ERROR(ValidateBox3("box_map", request.has_box_map(), request.box_map()));
  if (request.lod() > kMaxLod) {
    return InvalidArgumentError("lod: at most " + std::to_string(kMaxLod) + ", got " + std::to_string(request.lod()));
  }
  auto filter = FilterFromProto(request.filter());
  if (!filter.ok()) return filter.status();
  RegionQuery query;
  query.digest = RegionDigest(request);
  mapping::RegionPageRequest& page = query.page;
  const v1::Box3& box = request.box_map();
  page.min_m = Eigen::Vector3d(box.min_m().x(), box.min_m().y(), box.min_m().z());
  page.max_m = Eigen::Vector3d(box.max_m().x(), box.max_m().y(), box.max_m().z());
  page.lod = request.lod();
  page.filter = *filter;
  const size_t fit = (limits.max_message_bytes - std::min(limits.max_message_bytes, kResponseOverheadBytes)) /
                     kPackedCellBytes;
  const size_t cap = std::max<size_t>(1, std::min(limits.max_region_cells, fit));
  page.max_cells = request.max_cells() == 0 ? cap : std::min<size_t>(request.max_cells(), cap);
  if (!request.page_token().empty()) {
    auto cursor = DecodeRegionToken(request.page_token(), query.digest);
    if (!cursor.ok()) return cursor.status();
    page.after = *cursor;
  }
  (void)map;
  return query;
}

Status AnswerGetRegion(const MapHandle& map, const v1::GetRegionRequest& request, const AnswerLimits& limits,
                       v1::GetRegionResponse* response) {
  auto query = RegionQueryOf(map, request, limits);
  if (!query.ok()) return query.status();
  response->set_map_version(map.map().version());
  const mapping::RegionPage page = mapping::ReadRegionPage(map.map(), query->page);
  response->set_truncated(page.next.has_value());
  if (page.next) response->set_next_page_token(RegionPageToken(query->digest, *page.next));
  v1::PackedCells* packed = response->mutable_cells();
  packed->set_count(static_cast<uint32_t>(page.cells.size()));
  packed->set_cell_size_m(map.info().voxel_size_m * static_cast<double>(1u << request.lod()));
  AppendPackedRegionCells(page.cells, packed->mutable_data());
  return Status::Ok();
}

Status AnswerGetCostmap(const MapHandle& map, const v1::GetCostmapRequest& request, const AnswerLimits& limits,
                        v1::GetCostmapResponse* response) {
  MAPSERVER_RETURN_IF_ERROR(ValidateBox2("box_map", request.has_box_map(), request.box_map()));
  const double z_min = request.z_min_m(), z_max = request.z_max_m();
  if (!std::isfinite(z_min)) return InvalidArgumentError("z_min_m: must be finite");
  if (!std::isfinite(z_max)) return InvalidArgumentError("z_max_m: must be finite");
  if (z_max < z_min) {
    return InvalidArgumentError("z_max_m: must be at least z_min_m (got " + Number(z_max) + " < " + Number(z_min) + ")");
  }
  const double voxel_m = map.info().voxel_size_m;
  const double resolution_m = request.resolution_m() == 0.0 ? voxel_m : request.resolution_m();
  if (!std::isfinite(resolution_m) || resolution_m < voxel_m * (1.0 - 1e-9)) {
    return InvalidArgumentError("resolution_m: must be 0 (the voxel size) or at least the map's voxel size " +
                                Number(voxel_m) + " m, got " + Number(request.resolution_m()));
  }
  const v1::Box2& box = request.box_map();
  const double width_cells = GridCells(box.min_m().x(), box.max_m().x(), resolution_m);
  const double height_cells = GridCells(box.min_m().y(), box.max_m().y(), resolution_m);
  // A band holds whole rows: at most max_costmap_cells cells and what fits one message.
  const double budget_cells = std::min(
      static_cast<double>(limits.max_costmap_cells),
      static_cast<double>(limits.max_message_bytes - std::min(limits.max_message_bytes, kResponseOverheadBytes)) / 2.0);
  if (width_cells > budget_cells) {
    return InvalidArgumentError("box_map: a row of " + Number(width_cells) + " cells exceeds the grid limit of " +
                                Number(budget_cells) +
                                " cells per answer (limits.max_costmap_cells); use a narrower box or a coarser "
                                "resolution_m");
  }
  if (height_cells > static_cast<double>(std::numeric_limits<int32_t>::max())) {
    return InvalidArgumentError("box_map: " + Number(height_cells) + " rows exceed 2^31; use a smaller box or a "
                                "coarser resolution_m");
  }
  const auto width = static_cast<uint32_t>(width_cells);
  const auto total_height = static_cast<uint32_t>(height_cells);
  const uint64_t digest = CostmapDigest(request);
  uint32_t first_row = 0;
  if (!request.page_token().empty()) {
    auto row = DecodeCostmapToken(request.page_token(), digest);
    if (!row.ok()) return row.status();
    if (*row >= total_height) return InvalidArgumentError("page_token: starts after the grid's last row");
    first_row = *row;
  }
  const auto band_rows = static_cast<uint32_t>(std::min<double>(
      static_cast<double>(total_height - first_row), std::max(1.0, std::floor(budget_cells / std::max(1u, width)))));
  const double origin_x = box.min_m().x();
  const double origin_y = box.min_m().y() + static_cast<double>(first_row) * resolution_m;

  response->set_map_version(map.map().version());
  std::vector<Column> columns(static_cast<size_t>(width) * band_rows);
  if (!columns.empty()) {
    // The band's cells, block by block, straight into their columns: memory is the band's grid.
    mapping::RegionFilter everything;
    everything.min_reflectance = 0.f;
    const mapping::MultiClassMap& cells = map.map();
    const double limit_m = static_cast<double>(mapping::kBlockKeyOffset) * mapping::kBlockSide * voxel_m;
    const auto clamp = [&](double v) { return std::clamp(v, -limit_m, limit_m - voxel_m); };
    const Eigen::Vector3d lo_m(clamp(origin_x), clamp(origin_y), clamp(z_min));
    const Eigen::Vector3d hi_m(clamp(origin_x + width * resolution_m), clamp(origin_y + band_rows * resolution_m),
                               clamp(z_max));
    const mapping::CellIndex lo = cells.CellOfPoint(lo_m), hi = cells.CellOfPoint(hi_m);
    const std::vector<mapping::BlockCoord> coords = cells.BlocksOverlapping(lo, hi);
    size_t ahead = 0;
    for (size_t b = 0; b < coords.size(); ++b) {
      cells.ReadAhead(coords, b, ahead);
      cells.ReadBlockCells(coords[b], lo, hi, everything, [&](const mapping::CellReading& r) {
        const double z = static_cast<double>(r.center_m.z());
        if (z < z_min || z > z_max) return;
        const double i = std::floor((static_cast<double>(r.center_m.x()) - origin_x) / resolution_m);
        const double j = std::floor((static_cast<double>(r.center_m.y()) - origin_y) / resolution_m);
        if (i < 0 || j < 0 || i >= width || j >= band_rows) return;
        Column& column = columns[static_cast<size_t>(j) * width + static_cast<size_t>(i)];
        column.max_reflectance = std::max(column.max_reflectance, r.estimate.reflectance);
        if (r.estimate.reflectance >= kOccupiedReflectance) {
          column.occupied = true;
          column.occupied_type_sums[0] += static_cast<double>(r.estimate.types.p_static);
          column.occupied_type_sums[1] += static_cast<double>(r.estimate.types.p_movable);
          column.occupied_type_sums[2] += static_cast<double>(r.estimate.types.p_moving);
        }
      });
    }
  }
  std::string occupancy(columns.size(), '\0'), dominant(columns.size(), '\0');
  for (size_t c = 0; c < columns.size(); ++c) {
    occupancy[c] = static_cast<char>(OccupancyPercent(columns[c]));
    dominant[c] = static_cast<char>(DominantType(columns[c]));
  }
  response->mutable_origin_map_m()->set_x(origin_x);
  response->mutable_origin_map_m()->set_y(origin_y);
  response->set_resolution_m(resolution_m);
  response->set_width(width);
  response->set_height(band_rows);
  response->set_total_height(total_height);
  response->set_first_row(first_row);
  response->set_occupancy(std::move(occupancy));
  response->set_dominant_type(std::move(dominant));
  if (first_row + band_rows < total_height) {
    response->set_truncated(true);
    response->set_next_page_token(CostmapPageToken(digest, first_row + band_rows));
  }
  return Status::Ok();
}

v1::BlockChange BlockKeyChange(const mapping::BlockCoord& key, uint64_t version) {
  v1::BlockChange change;
  change.mutable_key()->set_bx(key.x);
  change.mutable_key()->set_by(key.y);
  change.mutable_key()->set_bz(key.z);
  change.set_version(version);
  return change;
}

v1::BlockChange ReadBlockChange(const MapHandle& map, const mapping::BlockCoord& key) {
  v1::BlockChange change;
  change.mutable_key()->set_bx(key.x);
  change.mutable_key()->set_by(key.y);
  change.mutable_key()->set_bz(key.z);
  change.set_version(map.map().BlockVersion(key).value_or(0));
  mapping::RegionFilter everything;
  everything.min_reflectance = 0.f;
  const mapping::CellIndex lo = mapping::CellOfLocal(key, 0), hi = mapping::CellOfLocal(key, mapping::kBlockCells - 1);
  std::string* data = change.mutable_cells()->mutable_data();
  uint32_t count = 0;
  // One block's cells come in its (z, y, x) order.
  map.map().ReadBlockCells(key, lo, hi, everything, [&](const mapping::CellReading& r) {
    AppendPackedCell(PackedCellOf({r.center_m, r.estimate.reflectance, r.estimate.types, r.estimate.last_break_scan}),
                     data);
    ++count;
  });
  change.mutable_cells()->set_count(count);
  change.mutable_cells()->set_cell_size_m(map.info().voxel_size_m);
  return change;
}

v1::MapInfo MapInfoOf(const MapHandle& map) {
  v1::MapInfo result;
  v1::MapInfo* out = &result;
  const MapSettings& info = map.info();
  out->set_map_id(info.map_id);
  if (const std::optional<GeodeticOrigin> origin = map.origin()) {
    out->mutable_origin()->set_lat_deg(origin->lat_deg);
    out->mutable_origin()->set_lon_deg(origin->lon_deg);
    out->mutable_origin()->set_alt_m(origin->alt_m);
  }
  out->set_voxel_size_m(info.voxel_size_m);
  out->set_max_range_m(info.max_range_m);
  out->set_block_size_cells(static_cast<uint32_t>(mapping::kBlockSide));
  out->set_has_road_network(map.roads() != nullptr);
  out->set_map_version(map.map().version());
  out->set_created_timestamp_s(info.created_timestamp_s);
  out->set_ray_tracing(mapping::RayTracingName(info.ray_tracing));
  out->set_road_layer(std::string(planning::RoadLayersName(info.road_layers)));
  return result;
}

}  // namespace mapserver::service
