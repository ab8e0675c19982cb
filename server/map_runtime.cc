#include "server/map_runtime.h"

#include <malloc.h>

#include <fcntl.h>
#include <spdlog/spdlog.h>
#include <sys/stat.h>
#include <unistd.h>

#include <algorithm>
#include <cctype>
#include <cerrno>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include "storage/ack_ledger.h"
#include <random>
#include <sstream>
#include <utility>

namespace mapserver {
namespace {

using json = nlohmann::json;

constexpr size_t kMaxEntityIdChars = 64;

double NowS() {
  return std::chrono::duration<double>(std::chrono::system_clock::now().time_since_epoch()).count();
}

bool IsIdChar(char c) {
  return (c >= 'A' && c <= 'Z') || (c >= 'a' && c <= 'z') || (c >= '0' && c <= '9') || c == '_' ||
         c == '.' || c == '-';
}

std::string Quoted(std::string_view text) {
  std::string quoted;
  quoted.reserve(text.size() + 2);
  quoted.push_back('"');
  quoted.append(text);
  quoted.push_back('"');
  return quoted;
}

// --- Map records: MapSettings as the JSON `metadata` of a storage::MapRecord. ---

std::string EncodeMapMetadata(const MapSettings& info) {
  json j;
  j["origin"] = nullptr;
  if (info.origin) {
    j["origin"] = {{"lat_deg", info.origin->lat_deg}, {"lon_deg", info.origin->lon_deg}, {"alt_m", info.origin->alt_m}};
  }
  j["voxel_size_m"] = info.voxel_size_m;
  j["max_range_m"] = info.max_range_m;
  j["ray_tracing"] = mapping::RayTracingName(info.ray_tracing);
  j["osm_path"] = info.osm_path;
  j["road_layer"] = planning::RoadLayersName(info.road_layers);
  j["created_timestamp_s"] = info.created_timestamp_s;
  return j.dump();
}

StatusOr<MapSettings> DecodeMapMetadata(const storage::MapRecord& record) {
  MapSettings info;
  info.map_id = record.id;
  try {
    const json j = json::parse(record.metadata);
    if (!j.at("origin").is_null()) {
      GeodeticOrigin origin;
      origin.lat_deg = j.at("origin").at("lat_deg").get<double>();
      origin.lon_deg = j.at("origin").at("lon_deg").get<double>();
      origin.alt_m = j.at("origin").at("alt_m").get<double>();
      // Maps stored before origins were optional got 0, 0, 0 when created without one (a point
      // in the Gulf of Guinea that no map of this server has ever been near): read as none.
      if (origin.lat_deg != 0.0 || origin.lon_deg != 0.0 || origin.alt_m != 0.0) info.origin = origin;
    }
    info.voxel_size_m = j.at("voxel_size_m").get<double>();
    info.max_range_m = j.at("max_range_m").get<double>();
    if (j.contains("ray_tracing")) {
      auto tracing = mapping::ParseRayTracing(j.at("ray_tracing").get<std::string>());
      if (!tracing.ok()) {
        return DataLossError("map " + Quoted(record.id) + ": corrupt map record: " + tracing.status().message());
      }
      info.ray_tracing = *tracing;
    }
    info.osm_path = j.at("osm_path").get<std::string>();
    if (j.contains("road_layer")) {
      const std::optional<uint8_t> layers = planning::ParseRoadLayers(j.at("road_layer").get<std::string>());
      if (!layers) return DataLossError("map " + Quoted(record.id) + ": corrupt map record: road_layer");
      info.road_layers = *layers;
    }
    info.created_timestamp_s = j.at("created_timestamp_s").get<double>();
  } catch (const json::exception& e) {
    return DataLossError("map " + Quoted(record.id) + ": corrupt map record: " + e.what());
  }
  return info;
}

mapping::MapConfig MapConfigOf(const MapSettings& info) {
  mapping::MapConfig config;
  config.voxel_size_m = info.voxel_size_m;
  config.max_range_m = info.max_range_m;
  config.ray_tracing = info.ray_tracing;
  return config;
}

// INVALID_ARGUMENT naming `<field>.lat_deg` etc. unless `o` is a point of the ellipsoid's ranges.
Status ValidateGeodetic(const std::string& field, const GeodeticOrigin& o) {
  if (!std::isfinite(o.lat_deg) || o.lat_deg < -90.0 || o.lat_deg > 90.0) {
    return InvalidArgumentError(field + ".lat_deg: must lie in [-90, 90], got " + std::to_string(o.lat_deg));
  }
  if (!std::isfinite(o.lon_deg) || o.lon_deg < -180.0 || o.lon_deg > 180.0) {
    return InvalidArgumentError(field + ".lon_deg: must lie in [-180, 180], got " + std::to_string(o.lon_deg));
  }
  if (!std::isfinite(o.alt_m)) return InvalidArgumentError(field + ".alt_m: must be finite");
  return Status::Ok();
}

Status ValidateNewMap(const NewMap& request) {
  MAPSERVER_RETURN_IF_ERROR(ValidateEntityId("map_id", request.map_id));
  if (request.origin) MAPSERVER_RETURN_IF_ERROR(ValidateGeodetic("origin", *request.origin));
  if (!request.osm_path.empty() && !request.origin) {
    return InvalidArgumentError("origin: required with osm_path (the roads are projected at the map's origin)");
  }
  const double voxel = request.voxel_size_m;
  if (voxel != 0.0 && (!std::isfinite(voxel) || voxel < kMinVoxelSizeM || voxel > kMaxVoxelSizeM)) {
    return InvalidArgumentError("voxel_size_m: must be 0 (default 0.2) or lie in [0.05, 2], got " +
                                std::to_string(voxel));
  }
  const double range = request.max_range_m;
  if (range != 0.0 && (!std::isfinite(range) || range < 0.0 || range > kMaxMaxRangeM)) {
    return InvalidArgumentError("max_range_m: must be 0 (default 80) or lie in (0, 1000], got " +
                                std::to_string(range));
  }
  if (!request.ray_tracing.empty()) {
    MAPSERVER_RETURN_IF_ERROR(mapping::ParseRayTracing(request.ray_tracing).status());
  }
  if (!request.road_layer.empty()) {
    if (!planning::ParseRoadLayers(request.road_layer)) {
      return InvalidArgumentError("road_layer: expected vehicle, foot or both, got \"" + request.road_layer + "\"");
    }
    if (request.osm_path.empty()) return InvalidArgumentError("road_layer: needs an osm_path (the map has no roads)");
  }
  if (!request.osm_path.empty()) {
    std::ifstream osm(request.osm_path, std::ios::binary);
    if (!osm) {
      return NotFoundError("osm_path: cannot read " + request.osm_path + ": " +
                           std::strerror(errno));
    }
  }
  return Status::Ok();
}

// Every stored block of the map into `map`.
Status RestoreStoredBlocks(storage::MapStore& store, const std::string& map_id,
                           mapping::MultiClassMap& map) {
  const storage::BlockBox everything{
      {-storage::kBlockPosLimit, -storage::kBlockPosLimit, -storage::kBlockPosLimit},
      {storage::kBlockPosLimit - 1, storage::kBlockPosLimit - 1, storage::kBlockPosLimit - 1}};
  Status restore_error = Status::Ok();
  const Status scan = store.ScanRegion(map_id, everything, [&](const storage::StoredBlock& block) {
    restore_error = map.RestoreBlock({block.pos.x, block.pos.y, block.pos.z}, block.bytes);
    return restore_error.ok();
  });
  MAPSERVER_RETURN_IF_ERROR(scan);
  if (!restore_error.ok()) {
    return DataLossError("map " + Quoted(map_id) + ": " + restore_error.message());
  }
  return Status::Ok();
}

}  // namespace

namespace {

localization::GeoPoint GeoPointOf(const GeodeticOrigin& origin) {
  return {origin.lat_deg, origin.lon_deg, origin.alt_m};
}

// The road network of a map with an osm_path (and so an origin).
StatusOr<std::shared_ptr<const MapRoads>> LoadRoadsOf(const MapSettings& info) {
  if (!info.origin) return FailedPreconditionError("origin: the map has an osm_path but no origin");
  return LoadMapRoads(info.osm_path, GeoPointOf(*info.origin), info.road_layers);
}

std::shared_ptr<const localization::GeoProjection> ProjectionAt(const GeodeticOrigin& origin) {
  auto projection = localization::GeoProjection::Create(GeoPointOf(origin));
  if (!projection.ok()) return nullptr;
  return std::make_shared<const localization::GeoProjection>(std::move(*projection));
}

}  // namespace

MapHandle::MapHandle(MapSettings info, std::unique_ptr<mapping::MultiClassMap> map, std::shared_ptr<const MapRoads> roads)
    : info_(std::move(info)), map_(std::move(map)), roads_(std::move(roads)) {
  // The origin was validated when the map was created; one that is not valid anymore leaves
  // the map without a projection rather than with a wrong one.
  if (info_.origin) {
    projection_ = ProjectionAt(*info_.origin);
    if (projection_ != nullptr) origin_ = info_.origin;
  }
}

std::optional<GeodeticOrigin> MapHandle::origin() const {
  std::lock_guard lock(origin_mutex_);
  return origin_;
}

std::shared_ptr<const localization::GeoProjection> MapHandle::projection() const {
  std::lock_guard lock(origin_mutex_);
  return projection_;
}

bool MapHandle::SetOriginIfNone(const GeodeticOrigin& origin) {
  std::lock_guard lock(origin_mutex_);
  if (origin_) return false;
  auto projection = ProjectionAt(origin);
  if (projection == nullptr) return false;
  origin_ = origin;
  projection_ = std::move(projection);
  return true;
}

Status ValidateEntityId(std::string_view field, std::string_view id) {
  if (id.empty()) return InvalidArgumentError(std::string(field) + ": required");
  if (id.size() > kMaxEntityIdChars) {
    return InvalidArgumentError(std::string(field) + ": at most 64 characters, got " +
                                std::to_string(id.size()));
  }
  for (size_t i = 0; i < id.size(); ++i) {
    if (!IsIdChar(id[i])) {
      return InvalidArgumentError(std::string(field) + ": character " + std::to_string(i) +
                                  " is not one of [A-Za-z0-9_.-]");
    }
  }
  // Ids name folders, files and URL path segments: "." and "..", hidden names and option-like
  // names are not ids.
  if (!std::isalnum(static_cast<unsigned char>(id.front()))) {
    return InvalidArgumentError(std::string(field) + ": must start with a letter or a digit");
  }
  return Status::Ok();
}

// --- MapHandle ---

uint64_t MapHandle::WaitForVersionAbove(uint64_t version, std::chrono::milliseconds timeout,
                                        const std::atomic<bool>& stop) {
  std::unique_lock lock(wait_mutex_);
  changed_.wait_for(lock, timeout,
                    [&] { return map_->version() > version || deleted() || stop.load(); });
  return map_->version();
}

void MapHandle::NotifyChanged() {
  { std::lock_guard lock(wait_mutex_); }
  changed_.notify_all();
  std::vector<std::function<void()>> listeners;
  {
    std::lock_guard lock(listeners_mutex_);
    for (const auto& [id, listener] : listeners_) listeners.push_back(listener);
  }
  for (const auto& listener : listeners) listener();
}

uint64_t MapHandle::AddChangeListener(std::function<void()> listener) {
  std::lock_guard lock(listeners_mutex_);
  const uint64_t id = next_listener_++;
  listeners_.emplace(id, std::move(listener));
  return id;
}

void MapHandle::RemoveChangeListener(uint64_t id) {
  std::lock_guard lock(listeners_mutex_);
  listeners_.erase(id);
}

// --- MapRuntime: opening and recovery ---

MapRuntime::MapRuntime(Options options, Stores stores)
    : stores_(std::move(stores)),
      options_(std::move(options)),
      budget_(options_.memory_budget_bytes > 0 ? std::make_shared<mapping::MemoryBudget>(options_.memory_budget_bytes)
                                               : nullptr) {}

namespace {

// A map's blocks as stored, for its block cache.
class StoredBlockSource : public mapping::BlockSource {
 public:
  StoredBlockSource(storage::MapStore& store, std::string map_id) : store_(store), map_id_(std::move(map_id)) {}
  StatusOr<std::vector<std::optional<std::string>>> LoadBlocks(std::span<const mapping::BlockCoord> coords) override {
    std::vector<storage::BlockPos> positions;
    positions.reserve(coords.size());
    for (const mapping::BlockCoord& c : coords) positions.push_back({c.x, c.y, c.z});
    auto stored = store_.MultiGet(map_id_, positions);
    if (!stored.ok()) return stored.status();
    std::vector<std::optional<std::string>> out;
    out.reserve(stored->size());
    for (auto& block : *stored) {
      out.push_back(block ? std::optional<std::string>(std::move(block->bytes)) : std::nullopt);
    }
    return out;
  }

 private:
  storage::MapStore& store_;
  const std::string map_id_;
};

}  // namespace

void MapRuntime::EnableBlockCache(const std::string& map_id, mapping::MultiClassMap& map) {
  if (budget_ == nullptr) return;
  mapping::CacheOptions cache;
  cache.source = std::make_unique<StoredBlockSource>(map_store(), map_id);
  cache.budget = budget_;
  cache.on_pressure = [wake = flusher_wake_] {
    {
      std::lock_guard lock(wake->mutex);
      wake->requested = true;
    }
    wake->wake.notify_all();
  };
  map.EnableBlockCache(std::move(cache));
}

MapRuntime::~MapRuntime() {
  const Status status = Close();
  if (!status.ok()) spdlog::error("map runtime: final flush failed: {}", status.ToString());
}

std::string MapRuntime::LostFrames::Describe() const {
  return "map " + Quoted(map_id) + " robot " + Quoted(robot_id) + ": seqs " + std::to_string(durable_seq + 1) + ".." +
         std::to_string(acknowledged_seq) + " (" + std::to_string(count()) +
         " frames acknowledged as durable) are missing from the scan log";
}

StatusOr<std::unique_ptr<MapRuntime>> MapRuntime::Open(const Options& options, Stores stores) {
  std::unique_ptr<MapRuntime> runtime(new MapRuntime(options, std::move(stores)));
  MAPSERVER_RETURN_IF_ERROR(runtime->LoadMaps());
  MAPSERVER_RETURN_IF_ERROR(runtime->LoadRobots());
  MAPSERVER_RETURN_IF_ERROR(runtime->FindLostFrames());
  if (options.flush_interval_s > 0.0) {
    runtime->flusher_ = std::thread([r = runtime.get()] { r->FlushLoop(); });
  }
  return runtime;
}

StatusOr<std::shared_ptr<MapHandle>> MapRuntime::LoadMap(const storage::MapRecord& record) {
  auto info = DecodeMapMetadata(record);
  if (!info.ok()) return info.status();
  auto map = mapping::MultiClassMap::Create(MapConfigOf(*info));
  if (!map.ok()) {
    return DataLossError("map " + Quoted(record.id) + ": bad stored settings: " + map.status().message());
  }
  EnableBlockCache(record.id, **map);
  // Counters before blocks, as in RefreshFromStore: where another node flushes the map meanwhile,
  // the blocks read are at least as new as the counters, and the next refresh reads the rest.
  // (Blocks first could restore older blocks under newer counters, which no refresh mends.)
  auto counters = map_store().GetCounters(record.id);
  if (!counters.ok()) return counters.status();
  MAPSERVER_RETURN_IF_ERROR(RestoreStoredBlocks(map_store(), record.id, **map));
  (*map)->RestoreCounters(counters->scans, counters->version);
  std::shared_ptr<const MapRoads> roads;
  if (!info->osm_path.empty()) {
    auto loaded = LoadRoadsOf(*info);
    if (loaded.ok()) {
      roads = *loaded;
    } else {
      // The map still serves; frames without a pose fall back to odometry.
      spdlog::error("map {}: road network not loaded: {}", record.id, loaded.status().ToString());
    }
  }
  auto handle = std::make_shared<MapHandle>(*info, std::move(*map), std::move(roads));
  handle->flushed_scans_ = counters->scans;
  handle->flushed_applied_ = counters->applied;
  handle->flushed_version_ = counters->version;
  spdlog::info("map {}: restored {} blocks, {} scans, version {}, applied log position {}", record.id,
               handle->map().Stats().blocks, counters->scans, counters->version, counters->applied);
  return handle;
}

Status MapRuntime::LoadMaps() {
  auto records = map_store().ListMaps();
  if (!records.ok()) return records.status();
  for (const storage::MapRecord& record : *records) {
    auto handle = LoadMap(record);
    if (!handle.ok()) return handle.status();
    maps_.emplace(record.id, std::move(*handle));
  }
  return Status::Ok();
}

// --- Cluster mode ---

StatusOr<std::vector<std::shared_ptr<MapHandle>>> MapRuntime::LoadNewMaps() {
  auto records = map_store().ListMaps();
  if (!records.ok()) return records.status();
  std::vector<std::shared_ptr<MapHandle>> loaded;
  for (const storage::MapRecord& record : *records) {
    {
      std::shared_lock lock(maps_mutex_);
      if (maps_.count(record.id) > 0) continue;
    }
    std::lock_guard flush_lock(flush_mutex_);  // not beside a create or delete of the same map
    {
      std::shared_lock lock(maps_mutex_);
      if (maps_.count(record.id) > 0) continue;
    }
    auto handle = LoadMap(record);
    if (handle.status().code() == StatusCode::kNotFound) continue;  // deleted meanwhile
    if (!handle.ok()) return handle.status();
    (*handle)->writer_ = false;
    {
      std::unique_lock lock(maps_mutex_);
      maps_.emplace(record.id, *handle);
    }
    spdlog::info("map {}: created on another node, now served here too", record.id);
    loaded.push_back(std::move(*handle));
  }
  return loaded;
}

Status CheckCountersNotBehind(std::string_view map_id, const storage::MapCounters& stored, uint64_t version,
                              uint64_t scans) {
  if (stored.version >= version && stored.scans >= scans) return Status::Ok();
  return UnavailableError("map " + Quoted(map_id) + ": the store answered counters of version " +
                          std::to_string(stored.version) + " (" + std::to_string(stored.scans) +
                          " scans), older than this node's copy at version " + std::to_string(version) + " (" +
                          std::to_string(scans) + " scans); a server that lags or recovers answered, read again later");
}

Status MapRuntime::RefreshFromStore(MapHandle& handle, bool always) {
  if (handle.writer()) {
    return FailedPreconditionError("map " + Quoted(handle.info().map_id) + ": this node writes it; nothing to refresh");
  }
  const std::string& id = handle.info().map_id;
  MAPSERVER_RETURN_IF_ERROR(AdoptStoredOrigin(handle));
  // Counters first: blocks read after them are at least as new (a newer block is read again at
  // the next refresh, which starts at the counters' version).
  auto counters = map_store().GetCounters(id);
  if (!counters.ok()) return counters.status();
  mapping::MultiClassMap& map = handle.map();
  const uint64_t before = map.version();
  MAPSERVER_RETURN_IF_ERROR(CheckCountersNotBehind(id, *counters, before, map.scan_count()));
  if (!always && counters->version <= before && counters->scans == map.scan_count()) return Status::Ok();
  Status restore = Status::Ok();
  MAPSERVER_RETURN_IF_ERROR(map_store().Changes(id, before, [&](const storage::StoredBlock& block) {
    restore = map.RestoreBlock(mapping::BlockCoord{block.pos.x, block.pos.y, block.pos.z}, block.bytes);
    return restore.ok();
  }));
  MAPSERVER_RETURN_IF_ERROR(restore);
  map.RestoreCounters(counters->scans, counters->version);
  {
    std::lock_guard lock(handle.bookkeeping_mutex_);
    handle.scan_positions_.clear();
    handle.flushed_scans_ = counters->scans;
    handle.flushed_applied_ = counters->applied;
    handle.flushed_version_ = counters->version;
  }
  handle.NotifyChanged();
  return Status::Ok();
}

Status MapRuntime::SetWriter(MapHandle& handle, bool writer) {
  std::lock_guard flush_lock(flush_mutex_);  // no flush of the map while its role changes
  std::unique_lock role_lock(handle.role_mutex_);  // nor a commit
  if (handle.writer() == writer) return Status::Ok();
  if (!writer) {
    std::lock_guard lock(handle.bookkeeping_mutex_);
    if (handle.map().version() != handle.flushed_version_ || !handle.scan_positions_.empty()) {
      return FailedPreconditionError("map " + Quoted(handle.info().map_id) +
                                     ": this node lost its write lease with frames integrated since its last flush");
    }
  }
  handle.writer_ = writer;
  spdlog::info("map {}: this node is now its {}", handle.info().map_id, writer ? "writer" : "reader");
  return Status::Ok();
}

// No flush_mutex_: a read of the record and a set-once of the handle's origin are safe beside a
// flush or AdoptOrigin (which stores the origin before it sets it), and the cluster thread's fill
// must not wait behind a whole flush.
Status MapRuntime::AdoptStoredOrigin(MapHandle& handle) {
  if (handle.origin()) return Status::Ok();
  auto record = map_store().GetMap(handle.info().map_id);
  if (!record.ok()) return record.status();
  auto stored = DecodeMapMetadata(*record);
  if (!stored.ok()) return stored.status();
  if (stored->origin && handle.SetOriginIfNone(*stored->origin)) {
    spdlog::info("map {}: origin {:.9f}, {:.9f}, {:.3f} m, as another node stored it", handle.info().map_id,
                 stored->origin->lat_deg, stored->origin->lon_deg, stored->origin->alt_m);
  }
  return Status::Ok();
}

storage::LogPosition MapRuntime::applied_position(MapHandle& handle) {
  std::lock_guard lock(handle.bookkeeping_mutex_);
  return handle.flushed_applied_;
}

Status MapRuntime::RefreshRobots() { return robots_->Refresh(); }

Status MapRuntime::FindLostFrames() {
  storage::AckLedger* ledger = stores_.ack_ledger;
  if (ledger == nullptr) return Status::Ok();
  if (ledger->dropped_tail_bytes() > 0) {
    spdlog::warn("{}: dropped a torn tail of {} bytes (a write cut by a crash, never acknowledged)", ledger->path(),
                 ledger->dropped_tail_bytes());
  }
  std::vector<LostFrames> lost;
  for (const auto& [key, acknowledged] : ledger->Snapshot()) {
    const auto& [map_id, robot_id] = key;
    if (maps_.count(map_id) == 0) continue;  // a deleted map's robots
    auto durable = scan_log().LastFor(map_id, robot_id);
    if (!durable.ok()) return durable.status();
    const uint64_t durable_seq = durable->value_or(0);
    if (acknowledged <= durable_seq) continue;
    lost.push_back({map_id, robot_id, durable_seq, acknowledged});
  }
  uint64_t total = 0;
  std::string text;
  for (const LostFrames& l : lost) {
    total += l.count();
    text += (text.empty() ? "" : "; ") + l.Describe();
    spdlog::error("DATA LOSS: {} (the database's write-ahead log was damaged or cut; storage.wal_recovery {})",
                  l.Describe(), storage::WalRecoveryName(options_.wal_recovery));
  }
  if (total > 0 && options_.refuse_lost_frames) {
    return DataLossError(std::to_string(total) + " acknowledged frames are lost: " + text +
                         " (storage.on_lost_frames is refuse; set it to report to start anyway)");
  }
  std::lock_guard lock(lost_mutex_);
  lost_ = std::move(lost);
  lost_frames_total_ = total;
  return Status::Ok();
}

std::vector<MapRuntime::LostFrames> MapRuntime::lost_frames() const {
  std::lock_guard lock(lost_mutex_);
  return lost_;
}

std::optional<MapRuntime::LostFrames> MapRuntime::TakeLostFrames(std::string_view map_id, std::string_view robot_id) {
  std::optional<LostFrames> found;
  {
    std::lock_guard lock(lost_mutex_);
    for (auto it = lost_.begin(); it != lost_.end(); ++it) {
      if (it->map_id == map_id && it->robot_id == robot_id) {
        found = *it;
        lost_.erase(it);
        break;
      }
    }
  }
  if (found && stores_.ack_ledger != nullptr) {
    // From now on the log's last seq is what this robot was told.
    const Status reconciled = stores_.ack_ledger->Record({{found->map_id, found->robot_id, found->durable_seq}});
    if (!reconciled.ok()) spdlog::error("ack ledger not reconciled (reported again at the next start): {}", reconciled.ToString());
  }
  return found;
}

Status MapRuntime::LoadRobots() {
  const std::string legacy_file =
      options_.data_dir.empty() ? std::string() : (std::filesystem::path(options_.data_dir) / kRobotsFileName).string();
  auto registry = RobotRegistry::Open(stores_.robot_store, legacy_file,
                                      [this](std::string_view map_id) { return maps_.count(map_id) > 0; });
  if (!registry.ok()) return registry.status();
  robots_ = std::move(*registry);
  return Status::Ok();
}

Status MapRuntime::ReplayScanLogs(const ReplayFrame& replay) {
  std::vector<std::shared_ptr<MapHandle>> handles;
  {
    std::shared_lock lock(maps_mutex_);
    for (const auto& [id, handle] : maps_) handles.push_back(handle);
  }
  for (const auto& handle : handles) {
    if (!handle->writer()) continue;  // another node integrates it (cluster mode)
    storage::LogPosition from = 0;
    {
      std::lock_guard lock(handle->bookkeeping_mutex_);
      from = handle->flushed_applied_ + 1;
    }
    size_t frames = 0, failed = 0;
    const Status status = scan_log().Replay(
        handle->info().map_id, from, [&](const storage::LogRecord& record) {
          ++frames;
          if (!replay) return true;
          const Status frame_status = replay(*handle, record);
          if (!frame_status.ok()) {
            ++failed;
            spdlog::error("map {}: replay of log position {} (robot {} seq {}) failed: {}",
                          handle->info().map_id, record.position, record.frame.robot_id,
                          record.frame.seq, frame_status.ToString());
          }
          return true;
        });
    MAPSERVER_RETURN_IF_ERROR(status);
    if (frames == 0) continue;
    if (!replay) {
      spdlog::warn("map {}: {} logged frames from position {} on are not replayed (no pipeline)",
                   handle->info().map_id, frames, from);
    } else {
      spdlog::info("map {}: replayed {} logged frames from position {} ({} failed)",
                   handle->info().map_id, frames, from, failed);
    }
  }
  return Status::Ok();
}

// --- Shutdown and flushing ---

void MapRuntime::BeginShutdown() {
  shutting_down_ = true;
  std::shared_lock lock(maps_mutex_);
  for (const auto& [id, handle] : maps_) handle->NotifyChanged();
}

Status MapRuntime::Close() {
  if (closed_) return Status::Ok();
  closed_ = true;
  BeginShutdown();
  {
    std::lock_guard lock(flusher_wake_->mutex);
    flusher_wake_->stop = true;
  }
  flusher_wake_->wake.notify_all();
  if (flusher_.joinable()) flusher_.join();
  return Flush();
}

void MapRuntime::FlushLoop() {
  const auto interval = std::chrono::duration_cast<std::chrono::milliseconds>(
      std::chrono::duration<double>(options_.flush_interval_s));
  FlusherWake& w = *flusher_wake_;
  std::unique_lock lock(w.mutex);
  while (!w.stop) {
    w.wake.wait_for(lock, interval, [&w] { return w.stop || w.requested; });
    if (w.stop) break;
    w.requested = false;
    lock.unlock();
    const Status status = Flush();
    if (!status.ok()) spdlog::error("map flush failed (retried later): {}", status.ToString());
    lock.lock();
  }
}

Status MapRuntime::Flush() {
  std::lock_guard flush_lock(flush_mutex_);
  std::vector<std::shared_ptr<MapHandle>> handles;
  {
    std::shared_lock lock(maps_mutex_);
    for (const auto& [id, handle] : maps_) handles.push_back(handle);
  }
  Status first_error = Status::Ok();
  for (const auto& handle : handles) {
    const Status status = FlushMapLocked(*handle);
    if (!status.ok() && first_error.ok()) first_error = status;
  }
  // The maps share the budget: blocks one map's reads loaded may have to make room elsewhere.
  for (const auto& handle : handles) handle->map().TrimToBudget();
  // Evicted blocks leave free heap pages behind, which glibc keeps unless asked: without this,
  // RSS grows by what evictions freed while the resident blocks stay within the budget.
  // At most once a second (a map over its budget flushes after every commit).
  if (budget_ != nullptr && std::chrono::steady_clock::now() - last_heap_trim_ >= std::chrono::seconds(1)) {
    malloc_trim(0);
    last_heap_trim_ = std::chrono::steady_clock::now();
  }
  return first_error;
}

Status MapRuntime::FlushMap(MapHandle& handle) {
  std::lock_guard flush_lock(flush_mutex_);
  return FlushMapLocked(handle);
}

void MapRuntime::SetCheckpointSource(CheckpointSource* source) { checkpoints_ = source; }

Status MapRuntime::FlushMapLocked(MapHandle& handle) {
  if (!handle.writer()) return Status::Ok();  // another node writes it (cluster mode)
  if (handle.deleted()) return Status::Ok();
  mapping::MultiClassMap& map = handle.map();
  const std::string& map_id = handle.info().map_id;
  CheckpointSource* source = checkpoints_.load();
  // Pinned before the snapshot: the applied position chosen below is at least every position
  // reported so far, so the source keeps what it may be asked for.
  struct Pin {
    CheckpointSource* source;
    const std::string& map_id;
    ~Pin() {
      if (source != nullptr) source->EndFlush(map_id);
    }
  } pin{source, map_id};
  if (source != nullptr) source->BeginFlush(map_id);
  const mapping::DirtyKeys dirty = map.TakeDirtyKeys();
  const std::vector<mapping::BlockCoord>& coords = dirty.coords;

  storage::MapCounters counters, stored_counters;
  {
    std::lock_guard lock(handle.bookkeeping_mutex_);
    if (coords.empty() && dirty.scans == handle.flushed_scans_ && dirty.version == handle.flushed_version_) {
      return Status::Ok();
    }
    // Every scan the counters will claim must have its log position reported.
    const auto first = handle.scan_positions_.upper_bound(handle.flushed_scans_);
    const auto last = handle.scan_positions_.upper_bound(dirty.scans);
    const auto reported = static_cast<uint32_t>(std::distance(first, last));
    if (reported < dirty.scans - handle.flushed_scans_) {
      map.MarkDirty(coords);
      spdlog::debug("map {}: flush deferred, {} of {} scans reported", map_id, reported,
                    dirty.scans - handle.flushed_scans_);
      return Status::Ok();
    }
    stored_counters = {handle.flushed_scans_, handle.flushed_version_, handle.flushed_applied_};
    storage::LogPosition applied = handle.flushed_applied_;
    for (auto it = first; it != last; ++it) applied = std::max(applied, it->second);
    counters = {dirty.scans, dirty.version, applied};
  }

  // The blocks go in parts of about options_.flush_part_bytes, each encoded only when it is
  // written, so that a flush holds one part encoded, not the whole dirty set. Parts before the
  // last keep the stored counters (a crash after them leaves blocks newer than the counters,
  // which replay's version rule handles); the last part writes the new counters and checkpoints.
  constexpr size_t kEncodeBlocks = 64;
  std::vector<storage::BlockWrite> part;
  size_t part_bytes = 0, part_begin = 0, next = 0, written = 0;
  std::vector<std::pair<storage::LogPosition, storage::RobotCheckpoint>> checkpoints;
  std::vector<storage::RobotCheckpoint> checkpoint_writes;
  // Writes `part`; a failure marks coords[part_begin..] dirty again. A part starts inside the
  // encode batch at `next`, so a later failure marks that whole batch again: a few stored
  // blocks more do no harm, one left out would be lost.
  const auto put_part = [&](bool last) -> Status {
    if (last && source != nullptr) {
      checkpoints = source->CheckpointsAt(map_id, counters.applied);
      checkpoint_writes.reserve(checkpoints.size());
      for (auto& [position, checkpoint] : checkpoints) checkpoint_writes.push_back(std::move(checkpoint));
    }
    const Status put = last ? map_store().PutBatch(map_id, part, counters, checkpoint_writes)
                            : map_store().PutBatch(map_id, part, stored_counters);
    if (!put.ok()) {
      map.MarkDirty(std::span(coords).subspan(part_begin));
      return put;
    }
    // Stored: evictable unless changed since (block cache).
    std::vector<std::pair<mapping::BlockCoord, uint64_t>> stored;
    stored.reserve(part.size());
    for (const storage::BlockWrite& write : part) stored.push_back({{write.pos.x, write.pos.y, write.pos.z}, write.version});
    map.BlocksStored(stored);
    map.TrimToBudget();
    written += part.size();
    part.clear();
    part_bytes = 0;
    part_begin = next;
    return Status::Ok();
  };
  while (next < coords.size()) {
    const size_t n = std::min(kEncodeBlocks, coords.size() - next);
    std::vector<mapping::DirtyBlock> encoded = map.EncodeBlocks(std::span(coords).subspan(next, n));
    std::vector<storage::BlockWrite> writes(encoded.size());
    {
      // Each block's own applied position: that of its last scan when reported (it may hold a
      // scan after the snapshot's), else the snapshot's.
      std::lock_guard lock(handle.bookkeeping_mutex_);
      for (size_t k = 0; k < encoded.size(); ++k) {
        const auto position = handle.scan_positions_.find(encoded[k].last_scan);
        writes[k].applied = position != handle.scan_positions_.end() ? std::max(position->second, counters.applied)
                                                                     : counters.applied;
      }
    }
    for (size_t k = 0; k < encoded.size(); ++k) {
      writes[k].pos = {encoded[k].coord.x, encoded[k].coord.y, encoded[k].coord.z};
      writes[k].version = encoded[k].version;
      writes[k].bytes = std::move(encoded[k].encoded);
      part_bytes += writes[k].bytes.size();
      part.push_back(std::move(writes[k]));
      const bool more = k + 1 < encoded.size() || next + n < coords.size();
      if (more && part_bytes >= options_.flush_part_bytes) MAPSERVER_RETURN_IF_ERROR(put_part(false));
    }
    next += n;
  }
  MAPSERVER_RETURN_IF_ERROR(put_part(true));
  const storage::LogPosition previous_applied = stored_counters.applied;
  if (source != nullptr && !checkpoints.empty()) {
    std::vector<std::pair<storage::LogPosition, std::string>> stored;
    for (size_t i = 0; i < checkpoints.size(); ++i) stored.emplace_back(checkpoints[i].first, checkpoint_writes[i].robot_id);
    source->CheckpointsStored(map_id, stored);
  }
  {
    std::lock_guard lock(handle.bookkeeping_mutex_);
    handle.scan_positions_.erase(handle.scan_positions_.begin(),
                                 handle.scan_positions_.upper_bound(counters.scans));
    handle.flushed_scans_ = counters.scans;
    handle.flushed_applied_ = counters.applied;
    handle.flushed_version_ = counters.version;
  }
  if (counters.applied > previous_applied) {
    const Status release = scan_log().Release(map_id, counters.applied);
    if (!release.ok()) {
      spdlog::warn("map {}: scan log release up to {} failed (redone next flush): {}", map_id,
                   counters.applied, release.ToString());
    }
  }
  spdlog::debug("map {}: flushed {} blocks at version {}, applied {}", map_id, written,
                counters.version, counters.applied);
  return Status::Ok();
}

// --- Maps ---

StatusOr<MapSettings> MapRuntime::CreateMap(const NewMap& request) {
  MAPSERVER_RETURN_IF_ERROR(ValidateNewMap(request));
  MapSettings info;
  info.map_id = request.map_id;
  info.origin = request.origin;
  info.voxel_size_m = request.voxel_size_m == 0.0 ? kDefaultVoxelSizeM : request.voxel_size_m;
  info.max_range_m = request.max_range_m == 0.0 ? kDefaultMaxRangeM : request.max_range_m;
  info.ray_tracing = request.ray_tracing.empty() ? options_.default_ray_tracing
                                                 : *mapping::ParseRayTracing(request.ray_tracing);
  info.osm_path = request.osm_path;
  info.road_layers = request.road_layer.empty() ? uint8_t{planning::kVehicleLayer}
                                                : *planning::ParseRoadLayers(request.road_layer);
  info.created_timestamp_s = NowS();

  auto map = mapping::MultiClassMap::Create(MapConfigOf(info));
  if (!map.ok()) return InvalidArgumentError("map settings: " + map.status().message());
  std::shared_ptr<const MapRoads> roads;
  if (!info.osm_path.empty()) {
    auto loaded = LoadRoadsOf(info);
    // At creation the file is the caller's input: one that is not a road network is a bad
    // argument, not lost data (on a restart, the same failure is DATA_LOSS).
    if (loaded.status().code() == StatusCode::kDataLoss) {
      return InvalidArgumentError("osm_path: " + loaded.status().message());
    }
    if (!loaded.ok()) return loaded.status();
    roads = *loaded;
  }

  std::lock_guard flush_lock(flush_mutex_);
  {
    std::shared_lock lock(maps_mutex_);
    if (maps_.count(info.map_id) > 0) {
      return AlreadyExistsError("map_id: map " + Quoted(info.map_id) + " already exists");
    }
  }
  storage::MapRecord record{info.map_id, info.map_id, EncodeMapMetadata(info)};
  const Status created = map_store().CreateMap(record);
  if (created.code() == StatusCode::kAlreadyExists) {
    return AlreadyExistsError("map_id: map " + Quoted(info.map_id) + " already exists");
  }
  MAPSERVER_RETURN_IF_ERROR(created);
  EnableBlockCache(info.map_id, **map);
  auto handle = std::make_shared<MapHandle>(info, std::move(*map), std::move(roads));
  // Nodes sharing the store: the creator writes the map unless another node, finding it first,
  // claimed it (its first flush would take the lease anyway).
  if (auto claim = map_store().ClaimWriter(info.map_id); claim.ok()) {
    handle->writer_ = claim->writer;
  } else {
    spdlog::warn("map {}: write lease not taken yet ({}); the first flush takes it", info.map_id,
                 claim.status().ToString());
  }
  {
    std::unique_lock lock(maps_mutex_);
    maps_.emplace(info.map_id, std::move(handle));
  }
  spdlog::info("map {} created (voxel {} m, range {} m, ray tracing {})", info.map_id,
               info.voxel_size_m, info.max_range_m, mapping::RayTracingName(info.ray_tracing));
  return info;
}

std::vector<MapSettings> MapRuntime::ListMaps() const {
  std::vector<MapSettings> out;
  std::shared_lock lock(maps_mutex_);
  for (const auto& [id, handle] : maps_) {
    out.push_back(handle->info());
    out.back().origin = handle->origin();
  }
  return out;
}

StatusOr<GeodeticOrigin> MapRuntime::AdoptOrigin(MapHandle& map, const GeodeticOrigin& origin) {
  MAPSERVER_RETURN_IF_ERROR(ValidateGeodetic("gnss", origin));
  // Serialised with create / delete / flush (which also write map records).
  std::lock_guard flush_lock(flush_mutex_);
  if (auto current = map.origin()) return *current;
  if (map.deleted()) return NotFoundError("map_id: map " + Quoted(map.info().map_id) + " was deleted");
  // Another node sharing the store may have given it one already.
  MAPSERVER_RETURN_IF_ERROR(AdoptStoredOrigin(map));
  if (auto current = map.origin()) return *current;
  MapSettings stored = map.info();
  stored.origin = origin;
  // Stored first: an origin the map used must survive a crash.
  MAPSERVER_RETURN_IF_ERROR(
      map_store().UpdateMap(storage::MapRecord{stored.map_id, stored.map_id, EncodeMapMetadata(stored)}));
  map.SetOriginIfNone(origin);
  spdlog::info("map {}: origin set from the first GNSS fix: {:.9f}, {:.9f}, {:.3f} m", stored.map_id, origin.lat_deg,
               origin.lon_deg, origin.alt_m);
  return *map.origin();
}

StatusOr<std::shared_ptr<MapHandle>> MapRuntime::FindMap(std::string_view map_id) const {
  MAPSERVER_RETURN_IF_ERROR(ValidateEntityId("map_id", map_id));
  std::shared_lock lock(maps_mutex_);
  const auto it = maps_.find(map_id);
  if (it == maps_.end()) return NotFoundError("map_id: unknown map " + Quoted(map_id));
  return it->second;
}

Status MapRuntime::DeleteMap(std::string_view map_id) {
  auto handle = FindMap(map_id);
  if (!handle.ok()) return handle.status();
  const std::string id(map_id);
  std::lock_guard flush_lock(flush_mutex_);
  MAPSERVER_RETURN_IF_ERROR(map_store().DeleteMap(id));
  {
    std::unique_lock lock(maps_mutex_);
    maps_.erase(id);
  }
  (*handle)->deleted_ = true;
  (*handle)->NotifyChanged();
  if (storage::AckLedger* ledger = stores_.ack_ledger) {
    if (Status forgot = ledger->ForgetMap(id); !forgot.ok()) spdlog::warn("map {}: {}", id, forgot.ToString());
  }
  auto last = scan_log().LastPosition(id);
  if (last.ok() && *last > 0) {
    const Status release = scan_log().Release(id, *last);
    if (!release.ok()) spdlog::warn("map {}: scan log release failed: {}", id, release.ToString());
  }
  robots_->ForgetMap(id);
  spdlog::info("map {} deleted", id);
  return Status::Ok();
}

// --- Robots ---

StatusOr<NewRobotToken> MapRuntime::RegisterRobot(std::string_view robot_id, std::string_view map_id,
                                                  RegisteredRobotRole role) {
  MAPSERVER_RETURN_IF_ERROR(ValidateEntityId("robot_id", robot_id));
  auto handle = FindMap(map_id);
  if (!handle.ok()) return handle.status();
  return robots_->Register(robot_id, map_id, role, NowS());
}

StatusOr<NewRobotToken> MapRuntime::RotateRobotToken(std::string_view map_id, std::string_view robot_id) {
  MAPSERVER_RETURN_IF_ERROR(ValidateEntityId("robot_id", robot_id));
  auto handle = FindMap(map_id);
  if (!handle.ok()) return handle.status();
  return robots_->Rotate(map_id, robot_id);
}

Status MapRuntime::RevokeRobot(std::string_view map_id, std::string_view robot_id) {
  MAPSERVER_RETURN_IF_ERROR(ValidateEntityId("robot_id", robot_id));
  auto handle = FindMap(map_id);
  if (!handle.ok()) return handle.status();
  return robots_->Revoke(map_id, robot_id);
}

StatusOr<std::vector<RobotStatus>> MapRuntime::ListRobots(std::string_view map_id) const {
  if (!map_id.empty()) {
    auto handle = FindMap(map_id);
    if (!handle.ok()) return handle.status();
  }
  std::map<std::pair<std::string, std::string>, bool> connected;
  {
    std::lock_guard lock(connected_mutex_);
    connected = connected_;
  }
  std::vector<RobotStatus> out;
  for (RobotRegistration& robot : robots_->List(map_id)) {
    RobotStatus status;
    auto last = stores_.scan_log.LastFor(robot.map_id, robot.robot_id);
    if (!last.ok()) return last.status();
    status.last_durable_seq = last->value_or(0);
    const auto it = connected.find({robot.map_id, robot.robot_id});
    status.connected = it != connected.end() && it->second;
    status.registration = std::move(robot);
    out.push_back(std::move(status));
  }
  return out;
}

std::optional<RobotRegistration> MapRuntime::FindRobotByToken(std::string_view token) const {
  return robots_->FindByToken(token);
}

StatusOr<RobotRegistration> MapRuntime::FindRobot(std::string_view map_id, std::string_view robot_id) const {
  return robots_->Find(map_id, robot_id);
}

void MapRuntime::SetRobotConnected(std::string_view map_id, std::string_view robot_id, bool connected) {
  std::lock_guard lock(connected_mutex_);
  connected_[{std::string(map_id), std::string(robot_id)}] = connected;
}

uint64_t MapRuntime::AddSessionEnder(std::string_view map_id, std::string_view robot_id, std::function<void()> end) {
  return robots_->AddSessionEnder(map_id, robot_id, std::move(end));
}

void MapRuntime::RemoveSessionEnder(uint64_t id) { robots_->RemoveSessionEnder(id); }

void MapRuntime::OnIntegrated(std::string_view map_id, uint32_t scan_index,
                              storage::LogPosition log_position) {
  std::shared_ptr<MapHandle> handle;
  {
    std::shared_lock lock(maps_mutex_);
    const auto it = maps_.find(map_id);
    if (it == maps_.end()) return;
    handle = it->second;
  }
  {
    std::lock_guard lock(handle->bookkeeping_mutex_);
    handle->scan_positions_[scan_index] = log_position;
  }
  handle->NotifyChanged();
}

}  // namespace mapserver
