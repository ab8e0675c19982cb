#include "server/api/map_service.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <condition_variable>
#include <functional>
#include <map>
#include <mutex>
#include <string>
#include <thread>
#include <tuple>
#include <utility>
#include <vector>

#include "client/packed_cells.h"
#include "server/api/grpc_status.h"
#include "server/api/unimplemented.h"
#include "server/core/mapping/export.h"
#include "server/core/mapping/keys.h"
#include "server/api/write_reactor.h"

namespace mapserver::api {
namespace {

// Room for a response's fields besides its bulk bytes.
constexpr size_t kResponseOverheadBytes = 4096;

grpc::ServerUnaryReactor* FinishUnary(grpc::CallbackServerContext* context, const Status& status) {
  grpc::ServerUnaryReactor* reactor = context->DefaultReactor();
  reactor->Finish(ToGrpcStatus(status));
  return reactor;
}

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
Eigen::AlignedBox3d ClampToMap(const MapHandle& map, Eigen::Vector3d min, Eigen::Vector3d max) {
  const double limit_m = static_cast<double>(mapping::kBlockKeyOffset) * mapping::kBlockSide *
                         map.info().voxel_size_m;
  const double upper_m = limit_m - map.info().voxel_size_m;
  for (int axis = 0; axis < 3; ++axis) {
    min[axis] = std::clamp(min[axis], -limit_m, upper_m);
    max[axis] = std::clamp(max[axis], -limit_m, upper_m);
  }
  return {min, max};
}

bool CenterInside(const Eigen::Vector3f& center, const Eigen::Vector3d& min,
                  const Eigen::Vector3d& max) {
  const Eigen::Vector3d c = center.cast<double>();
  return (c.array() >= min.array()).all() && (c.array() <= max.array()).all();
}

// --- Region answers ---

struct MergedCell {
  float reflectance = 0.f;
  std::array<double, 3> type_sums{};
  uint32_t last_break_scan = 0;
};

PackedCell ToPackedCell(const Eigen::Vector3f& center_m, float reflectance,
                        const DynamicProbabilities& types, uint32_t last_break_scan) {
  PackedCell cell;
  cell.center_x_m = center_m.x();
  cell.center_y_m = center_m.y();
  cell.center_z_m = center_m.z();
  cell.reflectance = reflectance;
  cell.p_static = types.p_static;
  cell.p_movable = types.p_movable;
  cell.p_moving = types.p_moving;
  cell.last_break_scan = last_break_scan;
  return cell;
}

using CellOrderKey = std::tuple<int32_t, int32_t, int32_t>;  // (z, y, x)

CellOrderKey OrderKey(const mapping::CellIndex& c) { return {c.z, c.y, c.x}; }

// Full-resolution cells, in (z, y, x) order.
std::vector<PackedCell> PackLod0(std::vector<mapping::CellReading> readings) {
  std::sort(readings.begin(), readings.end(), [](const auto& a, const auto& b) {
    return OrderKey(a.cell) < OrderKey(b.cell);
  });
  std::vector<PackedCell> cells;
  cells.reserve(readings.size());
  for (const mapping::CellReading& r : readings) {
    cells.push_back(ToPackedCell(r.center_m, r.estimate.reflectance, r.estimate.types,
                                 r.estimate.last_break_scan));
  }
  return cells;
}

// Groups of 2^lod cells per axis, merged (see the header), in (z, y, x) order of the groups.
std::vector<PackedCell> PackMerged(const std::vector<mapping::CellReading>& readings, uint32_t lod,
                                   double voxel_size_m) {
  std::map<CellOrderKey, MergedCell> groups;
  const int shift = static_cast<int>(lod);
  for (const mapping::CellReading& r : readings) {
    MergedCell& group = groups[{r.cell.z >> shift, r.cell.y >> shift, r.cell.x >> shift}];
    group.reflectance = std::max(group.reflectance, r.estimate.reflectance);
    group.type_sums[0] += static_cast<double>(r.estimate.types.p_static);
    group.type_sums[1] += static_cast<double>(r.estimate.types.p_movable);
    group.type_sums[2] += static_cast<double>(r.estimate.types.p_moving);
    group.last_break_scan = std::max(group.last_break_scan, r.estimate.last_break_scan);
  }
  const double edge_m = voxel_size_m * static_cast<double>(1u << lod);
  std::vector<PackedCell> cells;
  cells.reserve(groups.size());
  for (const auto& [key, group] : groups) {
    const auto& [gz, gy, gx] = key;
    const Eigen::Vector3f center((gx + 0.5) * edge_m, (gy + 0.5) * edge_m, (gz + 0.5) * edge_m);
    const double total = group.type_sums[0] + group.type_sums[1] + group.type_sums[2];
    DynamicProbabilities types;
    if (total > 0.0) {
      types.p_static = static_cast<float>(group.type_sums[0] / total);
      types.p_movable = static_cast<float>(group.type_sums[1] / total);
      types.p_moving = static_cast<float>(group.type_sums[2] / total);
    }
    cells.push_back(ToPackedCell(center, group.reflectance, types, group.last_break_scan));
  }
  return cells;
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

// --- Streaming: a writer thread per call ---

// The catch-up and then the live part of a change stream (see map.proto BlockChange).
Status StreamBlockChanges(const std::shared_ptr<MapHandle>& map, uint64_t since_version,
                          const MapRuntime& runtime, WorkerWriteReactor<v1::BlockChange>& writer) {
  // Every commit up to `covered` has completed (the map's version is stored after its blocks),
  // so BlocksChangedSince(cursor) taken afterwards holds all its changes.
  uint64_t cursor = since_version;
  uint64_t covered = map->map().version();
  while (true) {
    if (covered > cursor) {
      for (const auto& [coord, version] : map->map().BlocksChangedSince(cursor)) {
        if (!writer.Write(ReadBlockChange(*map, coord))) return Status::Ok();
      }
      cursor = covered;
    }
    if (runtime.shutting_down()) return Status::Ok();
    if (map->deleted()) {
      return NotFoundError("map_id: map " + map->info().map_id + " was deleted");
    }
    if (writer.cancelled()) return Status::Ok();
    covered = map->WaitForVersionAbove(cursor, std::chrono::milliseconds(kChangePollMs),
                                       runtime.shutdown_flag());
  }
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

Status AnswerGetRegion(const MapHandle& map, const v1::GetRegionRequest& request,
                       size_t max_message_bytes, v1::GetRegionResponse* response) {
  MAPSERVER_RETURN_IF_ERROR(ValidateBox3("box_map", request.has_box_map(), request.box_map()));
  if (request.lod() > kMaxLod) {
    return InvalidArgumentError("lod: at most 8, got " + std::to_string(request.lod()));
  }
  auto filter = FilterFromProto(request.filter());
  if (!filter.ok()) return filter.status();

  const Eigen::Vector3d min(request.box_map().min_m().x(), request.box_map().min_m().y(),
                            request.box_map().min_m().z());
  const Eigen::Vector3d max(request.box_map().max_m().x(), request.box_map().max_m().y(),
                            request.box_map().max_m().z());
  response->set_map_version(map.map().version());
  std::vector<mapping::CellReading> readings = map.map().ReadRegion(ClampToMap(map, min, max), *filter);
  std::erase_if(readings, [&](const auto& r) { return !CenterInside(r.center_m, min, max); });

  std::vector<PackedCell> cells = request.lod() == 0
                                      ? PackLod0(std::move(readings))
                                      : PackMerged(readings, request.lod(), map.info().voxel_size_m);
  const size_t fit = (max_message_bytes - std::min(max_message_bytes, kResponseOverheadBytes)) /
                     kPackedCellBytes;
  const size_t limit = request.max_cells() == 0 ? fit : std::min<size_t>(request.max_cells(), fit);
  response->set_truncated(cells.size() > limit);
  if (cells.size() > limit) cells.resize(limit);

  v1::PackedCells* packed = response->mutable_cells();
  packed->set_count(static_cast<uint32_t>(cells.size()));
  packed->set_cell_size_m(map.info().voxel_size_m * static_cast<double>(1u << request.lod()));
  packed->set_data(EncodePackedCells(cells));
  return Status::Ok();
}

Status AnswerGetCostmap(const MapHandle& map, const v1::GetCostmapRequest& request,
                        size_t max_message_bytes, v1::GetCostmapResponse* response) {
  MAPSERVER_RETURN_IF_ERROR(ValidateBox2("box_map", request.has_box_map(), request.box_map()));
  const double z_min = request.z_min_m(), z_max = request.z_max_m();
  if (!std::isfinite(z_min)) return InvalidArgumentError("z_min_m: must be finite");
  if (!std::isfinite(z_max)) return InvalidArgumentError("z_max_m: must be finite");
  if (z_max < z_min) {
    return InvalidArgumentError("z_max_m: must be at least z_min_m (got " + Number(z_max) + " < " +
                                Number(z_min) + ")");
  }
  const double voxel_m = map.info().voxel_size_m;
  const double resolution_m = request.resolution_m() == 0.0 ? voxel_m : request.resolution_m();
  if (!std::isfinite(resolution_m) || resolution_m < voxel_m * (1.0 - 1e-9)) {
    return InvalidArgumentError("resolution_m: must be 0 (the voxel size) or at least the map's "
                                "voxel size " + Number(voxel_m) + " m, got " +
                                Number(request.resolution_m()));
  }
  const v1::Box2& box = request.box_map();
  const double width_cells = GridCells(box.min_m().x(), box.max_m().x(), resolution_m);
  const double height_cells = GridCells(box.min_m().y(), box.max_m().y(), resolution_m);
  const double budget = static_cast<double>(max_message_bytes - std::min(max_message_bytes, kResponseOverheadBytes));
  if (2.0 * width_cells * height_cells > budget) {
    return InvalidArgumentError("box_map: a grid of " + Number(width_cells) + " x " +
                                Number(height_cells) + " cells exceeds the message size limit of " +
                                std::to_string(max_message_bytes) +
                                " bytes; use a smaller box or a coarser resolution_m");
  }
  const auto width = static_cast<uint32_t>(width_cells);
  const auto height = static_cast<uint32_t>(height_cells);
  const double origin_x = box.min_m().x(), origin_y = box.min_m().y();

  response->set_map_version(map.map().version());
  const Eigen::Vector3d min(origin_x, origin_y, z_min);
  const Eigen::Vector3d max(origin_x + width * resolution_m, origin_y + height * resolution_m, z_max);
  mapping::RegionFilter everything;
  everything.min_reflectance = 0.f;
  const std::vector<mapping::CellReading> readings =
      map.map().ReadRegion(ClampToMap(map, min, max), everything);

  std::vector<Column> columns(static_cast<size_t>(width) * height);
  for (const mapping::CellReading& r : readings) {
    const double z = static_cast<double>(r.center_m.z());
    if (z < z_min || z > z_max) continue;
    const double i = std::floor((static_cast<double>(r.center_m.x()) - origin_x) / resolution_m);
    const double j = std::floor((static_cast<double>(r.center_m.y()) - origin_y) / resolution_m);
    if (i < 0 || j < 0 || i >= width || j >= height) continue;
    Column& column = columns[static_cast<size_t>(j) * width + static_cast<size_t>(i)];
    column.max_reflectance = std::max(column.max_reflectance, r.estimate.reflectance);
    if (r.estimate.reflectance >= kOccupiedReflectance) {
      column.occupied = true;
      column.occupied_type_sums[0] += static_cast<double>(r.estimate.types.p_static);
      column.occupied_type_sums[1] += static_cast<double>(r.estimate.types.p_movable);
      column.occupied_type_sums[2] += static_cast<double>(r.estimate.types.p_moving);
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
  response->set_height(height);
  response->set_occupancy(std::move(occupancy));
  response->set_dominant_type(std::move(dominant));
  return Status::Ok();
}

v1::BlockChange ReadBlockChange(const MapHandle& map, const mapping::BlockCoord& key) {
  v1::BlockChange change;
  change.mutable_key()->set_bx(key.x);
  change.mutable_key()->set_by(key.y);
  change.mutable_key()->set_bz(key.z);
  change.set_version(map.map().BlockVersion(key).value_or(0));

  const double voxel_m = map.info().voxel_size_m;
  const double edge_m = voxel_m * mapping::kBlockSide;
  const Eigen::Vector3d corner(key.x * edge_m, key.y * edge_m, key.z * edge_m);
  const Eigen::Vector3d half_voxel = Eigen::Vector3d::Constant(voxel_m / 2);
  mapping::RegionFilter everything;
  everything.min_reflectance = 0.f;
  std::vector<mapping::CellReading> readings = map.map().ReadRegion(
      {corner + half_voxel, corner + Eigen::Vector3d::Constant(edge_m) - half_voxel}, everything);
  std::erase_if(readings, [&](const auto& r) { return !(mapping::BlockOfCell(r.cell) == key); });
  const std::vector<PackedCell> cells = PackLod0(std::move(readings));
  change.mutable_cells()->set_count(static_cast<uint32_t>(cells.size()));
  change.mutable_cells()->set_cell_size_m(voxel_m);
  change.mutable_cells()->set_data(EncodePackedCells(cells));
  return change;
}

grpc::ServerUnaryReactor* MapServiceImpl::GetRegion(grpc::CallbackServerContext* context,
                                                    const v1::GetRegionRequest* request,
                                                    v1::GetRegionResponse* response) {
  if (Status allowed = CheckCall(auth_, *context, Access::kRead); !allowed.ok()) return FinishUnary(context, allowed);
  auto map = runtime_->FindMap(request->map_id());
  if (!map.ok()) return FinishUnary(context, map.status());
  return FinishUnary(context, AnswerGetRegion(**map, *request, max_message_bytes_, response));
}

grpc::ServerUnaryReactor* MapServiceImpl::GetCostmap(grpc::CallbackServerContext* context,
                                                     const v1::GetCostmapRequest* request,
                                                     v1::GetCostmapResponse* response) {
  if (Status allowed = CheckCall(auth_, *context, Access::kRead); !allowed.ok()) return FinishUnary(context, allowed);
  auto map = runtime_->FindMap(request->map_id());
  if (!map.ok()) return FinishUnary(context, map.status());
  return FinishUnary(context, AnswerGetCostmap(**map, *request, max_message_bytes_, response));
}

grpc::ServerWriteReactor<v1::BlockChange>* MapServiceImpl::StreamChanges(
    grpc::CallbackServerContext* context, const v1::StreamChangesRequest* request) {
  if (Status allowed = CheckCall(auth_, *context, Access::kRead); !allowed.ok()) {
    return FinishedWriter<v1::BlockChange>(allowed);
  }
  auto map = runtime_->FindMap(request->map_id());
  if (!map.ok()) return FinishedWriter<v1::BlockChange>(map.status());
  const uint64_t since_version = request->since_version();
  MapRuntime* runtime = runtime_;
  return new WorkerWriteReactor<v1::BlockChange>(
      [handle = *map, since_version, runtime](WorkerWriteReactor<v1::BlockChange>& writer) {
        return StreamBlockChanges(handle, since_version, *runtime, writer);
      });
}

grpc::ServerWriteReactor<v1::ExportChunk>* MapServiceImpl::ExportMap(
    grpc::CallbackServerContext* context, const v1::ExportMapRequest* request) {
  if (Status allowed = CheckCall(auth_, *context, Access::kRead); !allowed.ok()) {
    return FinishedWriter<v1::ExportChunk>(allowed);
  }
  auto map = runtime_->FindMap(request->map_id());
  if (!map.ok()) return FinishedWriter<v1::ExportChunk>(map.status());
  auto format = ExportFormatFromProto(request->format());
  if (!format.ok()) return FinishedWriter<v1::ExportChunk>(format.status());
  return new WorkerWriteReactor<v1::ExportChunk>(
      [handle = *map, f = *format](WorkerWriteReactor<v1::ExportChunk>& writer) {
        return StreamExport(handle, f, writer);
      });
}

}  // namespace mapserver::api
