// The server's map runtime: every map of the storage it is given as a live MultiClassMap, plus
// the robot registrations. It works on the storage/ interfaces (ScanLog, MapStore, RobotStore,
// the optional AckLedger) and never opens a database itself: the server
// opens the data folder's RocksDB storage (server/data_dir.h) and owns it; tests may hand it the
// in-memory stores (storage/memory_storage.h). The gRPC services and the ingest pipeline work on
// it; it knows nothing of gRPC.
//
// Persistence (DESIGN §7):
// - map records: MapStore map record, `metadata` = JSON of MapSettings (origin or null, voxel
//   size, range, ray tracing, OSM path, creation time); rewritten once when a map without an
//   origin adopts the first GNSS fix;
// - cells: MapStore blocks (mapping::EncodeBlock), written by Flush together with the map
//   counters {scans, version, applied log position} in one atomic PutBatch; the scan log is then
//   released up to `applied`;
// - robots: RobotStore records (server/robot_registry.h: role, generation, salted token hashes,
//   never the tokens); a `<data_dir>/robots.json` of earlier versions is imported at Open into
//   an empty store and renamed to robots.json.migrated.
//
// Recovery: Open restores every map's blocks and counters from the store. ReplayScanLogs then
// hands every logged frame after a map's applied position to a ReplayFrame hook (the ingest
// pipeline's: it integrates the frame and reports it with OnIntegrated). A block restored with a
// version at or above a replayed scan's already holds it (MultiClassMap::Commit skips it), so
// every frame is applied to every block exactly once, provided scans are committed in log order.
//
// Applied-position bookkeeping: whoever integrates a logged frame reports
// OnIntegrated(map, scan index, log position) after its commit (position 0 for a scan that has
// no log record, e.g. in tests). A flush stores the map only when every scan up to the snapshot's
// scan count has been reported; otherwise it gives the blocks back and tries again next time
// (storing counters ahead of an unreported scan would make replay apply that scan twice).
//
// Thread-safety: every public method may be called concurrently, except Open/Close (one owner).
#pragma once

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <shared_mutex>
#include <string>
#include <string_view>
#include <thread>
#include <vector>

#include "server/core/mapping/multi_class_map.h"
#include "server/map_roads.h"
#include "server/robot_registry.h"
#include "server/secrets.h"
#include "common/status.h"
#include "storage/map_store.h"
#include "storage/robot_store.h"
#include "storage/scan_log.h"
#include "storage/wal_recovery.h"

namespace mapserver {

namespace storage {
class AckLedger;
}  // namespace storage

// A point on the WGS84 ellipsoid: the origin of a map's local ENU frame.
struct GeodeticOrigin {
  double lat_deg = 0.0;
  double lon_deg = 0.0;
  double alt_m = 0.0;  // above the ellipsoid
};

// A map's settings as the server keeps them (the client library's MapInfo is what callers see;
// the two share the namespace, so they must not share a name).
struct MapSettings {
  std::string map_id;
  // Absent while the map has none: it then takes the first GNSS fix a robot sends
  // (MapRuntime::AdoptOrigin). A MapHandle keeps the current origin itself (MapHandle::origin).
  std::optional<GeodeticOrigin> origin;
  double voxel_size_m = 0.2;
  double max_range_m = 80.0;
  // Maps stored before this setting existed trace every ray.
  mapping::RayTracing ray_tracing = mapping::RayTracing::kEveryRay;
  std::string osm_path;  // "" for none
  // The roads the localizer weighs scans against (planning::RoadLayerBits); maps stored before
  // this setting existed use the vehicle roads.
  uint8_t road_layers = planning::kVehicleLayer;
  double created_timestamp_s = 0.0;
};

// What CreateMap takes; zero voxel size / range use the defaults.
struct NewMap {
  std::string map_id;
  std::optional<GeodeticOrigin> origin;  // required with osm_path
  double voxel_size_m = 0.0;
  double max_range_m = 0.0;
  // "every_ray" or "end_cell"; "" uses the server's maps.ray_tracing.
  std::string ray_tracing;
  std::string osm_path;
  // "vehicle", "foot" or "both" (planning::ParseRoadLayers); "" is vehicle. Only with osm_path.
  std::string road_layer;
};

inline constexpr double kDefaultVoxelSizeM = 0.2;
inline constexpr double kMinVoxelSizeM = 0.05;
inline constexpr double kMaxVoxelSizeM = 2.0;
inline constexpr double kDefaultMaxRangeM = 80.0;
inline constexpr double kMaxMaxRangeM = 1000.0;

struct RobotStatus {
  RobotRegistration registration;
  uint64_t last_durable_seq = 0;  // from the scan log; 0 if none
  bool connected = false;         // as reported by SetRobotConnected
};

// INVALID_ARGUMENT naming `field` unless `id` has 1 to 64 characters of [A-Za-z0-9_.-], the
// first a letter or a digit (so "." and ".." are not ids).
Status ValidateEntityId(std::string_view field, std::string_view id);

// UNAVAILABLE when counters read from the store are older than a node's copy of the map at
// `version` with `scans`: stored counters only grow, so such a read came from a server that lags
// or recovers (a refresh or takeover on it would set the map back and replay frames twice).
Status CheckCountersNotBehind(std::string_view map_id, const storage::MapCounters& stored, uint64_t version,
                              uint64_t scans);

// One live map. Shared by the runtime and the calls reading it (a deleted map stays readable
// by calls that already hold it; `deleted()` tells them).
class MapHandle {
 public:
  // `roads`: the map's road network, null when it has none.
  MapHandle(MapSettings info, std::unique_ptr<mapping::MultiClassMap> map,
            std::shared_ptr<const MapRoads> roads = nullptr);

  // The map's settings; their `origin` is the one at creation or load (see origin()).
  const MapSettings& info() const { return info_; }
  // The geodetic origin of the map frame now; nullopt until the map has one.
  std::optional<GeodeticOrigin> origin() const;
  // Map frame <-> latitude/longitude (LocalCartesian at the origin); null while the map has no
  // origin (geodetic answers are then FAILED_PRECONDITION or left out).
  std::shared_ptr<const localization::GeoProjection> projection() const;
  // The road network (OSM) or null.
  const std::shared_ptr<const MapRoads>& roads() const { return roads_; }
  mapping::MultiClassMap& map() { return *map_; }
  const mapping::MultiClassMap& map() const { return *map_; }
  bool deleted() const { return deleted_.load(); }
  // Whether this node integrates the map's frames and writes its blocks (always, unless the
  // scan log is shared by the nodes of a cluster and another node holds the map's write lease:
  // this node then appends its robots' frames, and reads the map from the store).
  bool writer() const { return writer_.load(); }
  // Held shared while a frame is committed into the map, exclusively while its role changes
  // (MapRuntime::SetWriter), so that a reader's copy never takes a frame.
  std::shared_mutex& role_mutex() { return role_mutex_; }

  // Blocks until the map's version exceeds `version`, the map is deleted, `stop` turns true,
  // or `timeout` passes; returns the map's version then. Woken by OnIntegrated and deletion;
  // also polls, so commits that are not reported are seen within `timeout`.
  uint64_t WaitForVersionAbove(uint64_t version, std::chrono::milliseconds timeout,
                               const std::atomic<bool>& stop);

  // Calls `listener` after every change notification (an integrated scan reported by
  // OnIntegrated, the map's deletion, the runtime's shutdown) until RemoveChangeListener, from
  // the thread that notified: it must be short and must not block (event streams post a
  // wake-up). Returns the id to remove it with.
  uint64_t AddChangeListener(std::function<void()> listener);
  void RemoveChangeListener(uint64_t id);

 private:
  friend class MapRuntime;
  void NotifyChanged();

  // Sets the origin when the map has none (AdoptOrigin); false when it had one already.
  bool SetOriginIfNone(const GeodeticOrigin& origin);

  const MapSettings info_;
  const std::unique_ptr<mapping::MultiClassMap> map_;
  mutable std::mutex origin_mutex_;
  std::optional<GeodeticOrigin> origin_;                               // guarded by origin_mutex_
  std::shared_ptr<const localization::GeoProjection> projection_;  // guarded by origin_mutex_
  const std::shared_ptr<const MapRoads> roads_;
  std::atomic<bool> deleted_{false};
  std::atomic<bool> writer_{true};
  std::shared_mutex role_mutex_;
  std::mutex wait_mutex_;
  std::condition_variable changed_;
  std::mutex listeners_mutex_;
  std::map<uint64_t, std::function<void()>> listeners_;  // guarded by listeners_mutex_
  uint64_t next_listener_ = 1;                            // guarded by listeners_mutex_

  // Flush bookkeeping, guarded by bookkeeping_mutex_.
  std::mutex bookkeeping_mutex_;
  std::map<uint32_t, storage::LogPosition> scan_positions_;  // reported, not yet flushed
  uint32_t flushed_scans_ = 0;                  // scans held by the stored counters
  storage::LogPosition flushed_applied_ = 0;    // applied position of the stored counters
  uint64_t flushed_version_ = 0;
};

// Where a flush gets the robots' checkpoints (the ingest pipeline's state as of the applied
// log position, storage::RobotCheckpoint) to store with the counters, so that recovery resumes
// each robot's pipeline exactly where the stored map is. Implemented by the IngestHub.
// Thread-safety: called from the flushing thread; implementations synchronise.
class CheckpointSource {
 public:
  virtual ~CheckpointSource() = default;
  // Between BeginFlush and EndFlush the source keeps every checkpoint the flush may ask for
  // (the applied position is chosen in between).
  virtual void BeginFlush(const std::string& map_id) = 0;
  virtual void EndFlush(const std::string& map_id) = 0;
  // The checkpoint of each robot of the map as of `applied` (after its last frame at or before
  // that log position), for the robots whose stored one is older; with their positions.
  virtual std::vector<std::pair<storage::LogPosition, storage::RobotCheckpoint>> CheckpointsAt(
      const std::string& map_id, storage::LogPosition applied) = 0;
  // Those checkpoints were stored.
  virtual void CheckpointsStored(const std::string& map_id,
                                 const std::vector<std::pair<storage::LogPosition, std::string>>& robots) = 0;
};

class MapRuntime {
 public:
  // Integrates one logged frame during recovery (see the file comment). An error is logged and
  // the frame skipped.
  using ReplayFrame =
      std::function<Status(MapHandle& map, const storage::LogRecord& record)>;

  struct Options {
    // The data folder, for the robots.json of earlier versions to import ("" for none); with
    // OpenDataDirRuntime (server/data_dir.h) also the database and the ledger.
    std::string data_dir;
    // Period of the background flush [s]; <= 0 disables the thread (Flush by hand).
    double flush_interval_s = 5.0;
    // How maps created without a ray_tracing setting trace rays.
    mapping::RayTracing default_ray_tracing = mapping::RayTracing::kEndCell;
    // How the database treats a damaged write-ahead log (storage.wal_recovery): used by
    // OpenDataDirRuntime, and named by the runtime when it finds acknowledged frames lost.
    storage::WalRecovery wal_recovery = storage::WalRecovery::kPointInTime;
    // A start that finds acknowledged frames missing fails (DATA_LOSS) instead of serving
    // (storage.on_lost_frames = "refuse").
    bool refuse_lost_frames = false;
    // Bytes the resident blocks of all maps may hold together (maps.memory_budget_bytes); the
    // others are read from the map store when needed (MultiClassMap::EnableBlockCache). 0: every
    // block stays resident.
    size_t memory_budget_bytes = 0;
    // A flush writes its blocks in parts of about this many encoded bytes, encoding each part
    // only when it is written; the counters go with the last part.
    size_t flush_part_bytes = size_t{16} << 20;
  };

  // Acknowledged frames a start found missing: the ledger (<data_dir>/acked.ledger) said
  // `acknowledged_seq`, the scan log holds only up to `durable_seq`.
  struct LostFrames {
    std::string map_id;
    std::string robot_id;
    uint64_t durable_seq = 0;
    uint64_t acknowledged_seq = 0;
    uint64_t count() const { return acknowledged_seq - durable_seq; }
    // "map m robot r: seqs 11..20 (10 acknowledged frames) are lost".
    std::string Describe() const;
  };

  // The storage a runtime works on. Every store must outlive the runtime (`keep_alive`, when
  // set, is released after the runtime closed: for a runtime that is the storage's only user).
  struct Stores {
    storage::ScanLog& scan_log;
    storage::MapStore& map_store;
    storage::RobotStore& robot_store;
    // The acknowledged-frames ledger the scan log records in (ack_ledger.h); null for none (no
    // lost-frames detection).
    storage::AckLedger* ack_ledger = nullptr;
    std::shared_ptr<void> keep_alive = nullptr;
  };

  // Loads every map of `stores` with its stored blocks and counters and the robot
  // registrations (importing `<data_dir>/robots.json` into an empty robot store, see
  // RobotRegistry::Open), compares the scan logs with the acknowledged-frames ledger, and
  // starts the flush thread. Errors: those of the storage, DATA_LOSS for a corrupt map record,
  // block, robot record or robots file, and for acknowledged frames missing with
  // refuse_lost_frames.
  static StatusOr<std::unique_ptr<MapRuntime>> Open(const Options& options, Stores stores);

  // Frames found lost at Open and not yet reported to their robot (see TakeLostFrames).
  std::vector<LostFrames> lost_frames() const;
  // All lost acknowledged frames found at Open (for /metrics), reported or not.
  uint64_t lost_frames_total() const { return lost_frames_total_; }
  // The robot's loss, once: the caller (its next ingest session) reports it with DATA_LOSS;
  // the ledger is then reconciled with the log, so the robot's next session is accepted and
  // a restart does not report it again.
  std::optional<LostFrames> TakeLostFrames(std::string_view map_id, std::string_view robot_id);
  // Close()s.
  ~MapRuntime();
  MapRuntime(const MapRuntime&) = delete;
  MapRuntime& operator=(const MapRuntime&) = delete;

  // Replays every map's scan log after its applied position through `replay` (nullptr: a
  // default that only logs how many frames wait). Call once after Open, before serving.
  Status ReplayScanLogs(const ReplayFrame& replay);

  // Wakes every waiter (change streams end) and refuses new waits; Close does it too.
  void BeginShutdown();
  bool shutting_down() const { return shutting_down_.load(); }
  const std::atomic<bool>& shutdown_flag() const { return shutting_down_; }

  // Stops the flush thread and flushes every map one last time. Idempotent; the first error.
  Status Close();

  // --- Maps. Messages name the API fields (map_id, origin.lat_deg, voxel_size_m, ...). ---
  // INVALID_ARGUMENT for a bad id, origin, voxel size (0.05..2 m) or range (0..1000 m];
  // NOT_FOUND for an unreadable osm_path, INVALID_ARGUMENT / DATA_LOSS for one that is not an
  // OSM file with vehicle roads (the road network is loaded here); ALREADY_EXISTS for a taken id.
  StatusOr<MapSettings> CreateMap(const NewMap& request);
  // Ordered by id.
  std::vector<MapSettings> ListMaps() const;
  // The map, its blocks, its scan log records and its robot registrations. NOT_FOUND if unknown.
  Status DeleteMap(std::string_view map_id);
  // NOT_FOUND "map_id: unknown map \"x\"" (INVALID_ARGUMENT for a malformed id).
  StatusOr<std::shared_ptr<MapHandle>> FindMap(std::string_view map_id) const;
  // Gives a map without an origin `origin` (the first GNSS fix a robot sent), stored with the
  // map record before it is used. Returns the map's origin afterwards (an earlier one stays).
  // Errors: INVALID_ARGUMENT naming `gnss.lat_deg` etc. for a fix outside the ellipsoid's
  // ranges; the storage's.
  StatusOr<GeodeticOrigin> AdoptOrigin(MapHandle& map, const GeodeticOrigin& origin);

  // --- Robots. ---
  // Registers (or re-registers, with a new token) a robot for an existing map; the token is
  // returned here only (robot_registry.h keeps a salted hash). INVALID_ARGUMENT for a bad
  // robot_id; NOT_FOUND for an unknown map.
  StatusOr<NewRobotToken> RegisterRobot(std::string_view robot_id, std::string_view map_id,
                                        RegisteredRobotRole role);
  // A new token for a registered robot, or its registration removed; the robot's open sessions
  // end (AddSessionEnder). NOT_FOUND naming map_id or robot_id.
  StatusOr<NewRobotToken> RotateRobotToken(std::string_view map_id, std::string_view robot_id);
  Status RevokeRobot(std::string_view map_id, std::string_view robot_id);
  // `end` is called when the robot is re-registered, rotated or revoked, until removed.
  uint64_t AddSessionEnder(std::string_view map_id, std::string_view robot_id, std::function<void()> end);
  void RemoveSessionEnder(uint64_t id);
  // The robots of `map_id` ("" for every map), ordered by (map, robot). NOT_FOUND for an
  // unknown map.
  StatusOr<std::vector<RobotStatus>> ListRobots(std::string_view map_id) const;
  // The registration of the robot on the map; NOT_FOUND if not registered.
  StatusOr<RobotRegistration> FindRobot(std::string_view map_id, std::string_view robot_id) const;
  // The registration whose token is `token`, if any (constant-time comparisons).
  std::optional<RobotRegistration> FindRobotByToken(std::string_view token) const;
  // Set by the ingest sessions; shown by ListRobots.
  void SetRobotConnected(std::string_view map_id, std::string_view robot_id, bool connected);

  // --- Integration bookkeeping and flushing. ---
  // Scan `scan_index` of the map was committed from the log record at `log_position` (0: none).
  // Wakes the map's change-stream waiters. Unknown maps are ignored.
  void OnIntegrated(std::string_view map_id, uint32_t scan_index, storage::LogPosition log_position);
  // Stores the dirty blocks, counters and robot checkpoints (`source`, see CheckpointSource;
  // null: none) of every map, then releases their logs. The first error (the other maps are
  // still flushed; failed blocks stay dirty). `source` must stay valid until it is replaced or
  // the runtime is closed.
  void SetCheckpointSource(CheckpointSource* source);
  Status Flush();
  // The same for one map. Returns OK without writing when scans are still unreported.
  Status FlushMap(MapHandle& handle);

  // --- Cluster mode (a scan log shared by nodes, MapStore::ClaimWriter; server/cluster_sync.h
  // drives these). ---
  // The maps of the store that this runtime does not hold yet (created on other nodes), loaded
  // as readers (writer() false); returns them.
  StatusOr<std::vector<std::shared_ptr<MapHandle>>> LoadNewMaps();
  // Brings a map this node reads up to the store: the counters, then the blocks changed since
  // the map's version; wakes the map's change streams when it moved. Skipped while the counters
  // did not move, unless `always` (a takeover: blocks of an interrupted flush can be newer than
  // the counters). FAILED_PRECONDITION for a map this node writes.
  Status RefreshFromStore(MapHandle& handle, bool always = false);
  // The map's writer role: reader -> writer after a refresh (the caller then replays the log
  // after applied_position()); writer -> reader only when nothing was integrated since the
  // last flush (FAILED_PRECONDITION otherwise: the node's copy holds frames no store has, and
  // only a restart drops them).
  Status SetWriter(MapHandle& handle, bool writer);
  // Gives a map without an origin the one its stored record has (adopted on another node).
  // Takes no lock that a flush holds.
  Status AdoptStoredOrigin(MapHandle& handle);
  // The log position the stored map has applied (as last flushed or refreshed).
  storage::LogPosition applied_position(MapHandle& handle);
  // Reads the robot registrations again from the robot store (robots registered on other nodes).
  Status RefreshRobots();

  storage::ScanLog& scan_log() { return stores_.scan_log; }
  storage::MapStore& map_store() { return stores_.map_store; }
  // The budget the maps' resident blocks share; null without one.
  const std::shared_ptr<mapping::MemoryBudget>& memory_budget() const { return budget_; }

 private:
  MapRuntime(Options options, Stores stores);

  Status LoadMaps();
  // One map as stored: its blocks, counters and road network. maps_ not touched.
  StatusOr<std::shared_ptr<MapHandle>> LoadMap(const storage::MapRecord& record);
  Status LoadRobots();
  Status FindLostFrames();
  void FlushLoop();
  Status FlushMapLocked(MapHandle& handle);  // flush_mutex_ held
  // Bounds `map`'s memory with budget_ (no-op without one), reading its blocks from the store.
  void EnableBlockCache(const std::string& map_id, mapping::MultiClassMap& map);

  // First: its keep_alive is released after everything else is gone.
  const Stores stores_;
  const Options options_;
  std::atomic<CheckpointSource*> checkpoints_{nullptr};

  mutable std::shared_mutex maps_mutex_;
  std::map<std::string, std::shared_ptr<MapHandle>, std::less<>> maps_;  // guarded by maps_mutex_
  // Serialises flushes with each other and with create/delete (so a flush never writes the
  // blocks of a map being deleted).
  std::mutex flush_mutex_;
  std::chrono::steady_clock::time_point last_heap_trim_;  // guarded by flush_mutex_

  std::unique_ptr<RobotRegistry> robots_;
  mutable std::mutex connected_mutex_;
  std::map<std::pair<std::string, std::string>, bool> connected_;  // guarded by connected_mutex_

  mutable std::mutex lost_mutex_;
  std::vector<LostFrames> lost_;  // guarded by lost_mutex_
  uint64_t lost_frames_total_ = 0;

  std::atomic<bool> shutting_down_{false};
  const std::shared_ptr<mapping::MemoryBudget> budget_;
  // Shared with the maps, which may ask for a flush early (a map handle can outlive the runtime).
  struct FlusherWake {
    std::mutex mutex;
    std::condition_variable wake;
    bool stop = false;       // guarded by mutex
    bool requested = false;  // guarded by mutex: a map over the budget waits for a flush
  };
  const std::shared_ptr<FlusherWake> flusher_wake_ = std::make_shared<FlusherWake>();
  std::thread flusher_;
  bool closed_ = false;
};

}  // namespace mapserver
