// C++ client of the map server: a remote API of its own (not an in-process interface), so that
// every network failure is a `Status` the caller handles, never a crash.
//
// Thread-safety: a MapClient may be used from several threads at once (gRPC channels and stubs
// are thread-safe); moving it is not thread-safe. A moved-from client may only be assigned to
// or destroyed.
#pragma once

#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "common/packed_cells.h"
#include "common/dynamic_probabilities.h"
#include "common/pose.h"
#include "common/status.h"

namespace mapserver::client {

struct ClientOptions {
  // Bearer token sent with every call (`authorization: Bearer <token>`); empty sends none.
  std::string token;
  // Deadline of each call [s]; must be finite and > 0.
  double timeout_s = 10.0;
  // TLS: verify the server against these PEM root certificates (empty with `tls`: the system's).
  bool tls = false;
  std::string tls_root_certs_pem;
};

// The answer of a health check (grpc.health.v1).
enum class HealthState { kUnknown, kServing, kNotServing, kServiceUnknown };

// "UNKNOWN", "SERVING", "NOT_SERVING", "SERVICE_UNKNOWN".
std::string_view HealthStateName(HealthState state);

// A point on the WGS84 ellipsoid.
struct Geodetic {
  double lat_deg = 0.0;
  double lon_deg = 0.0;
  double alt_m = 0.0;  // above the ellipsoid
};

// AdminService.CreateMap arguments; 0 values let the server use its defaults.
struct MapSpec {
  std::string map_id;
  // Absent: the map takes the first GNSS fix a robot sends (required with osm_path).
  std::optional<Geodetic> origin;
  double voxel_size_m = 0.0;
  double max_range_m = 0.0;
  std::string osm_path;  // on the server; empty for none
  std::string ray_tracing;  // "every_ray" or "end_cell"; empty: the server's default
  std::string road_layer;   // "vehicle", "foot" or "both" (with osm_path); empty: vehicle
};

struct MapInfo {
  std::string map_id;
  std::optional<Geodetic> origin;  // absent while the map has none
  double voxel_size_m = 0.0;
  double max_range_m = 0.0;
  uint32_t block_size_cells = 0;
  bool has_road_network = false;
  uint64_t map_version = 0;
  double created_timestamp_s = 0.0;
  std::string ray_tracing;
  std::string road_layer;
};

enum class RobotRole { kUnspecified = 0, kMapper = 1, kLocalizeOnly = 2, kViewer = 3 };

// "mapper", "localize-only", "viewer", "unspecified"; and back (nullopt for other text).
std::string_view RobotRoleName(RobotRole role);
std::optional<RobotRole> ParseRobotRole(std::string_view name);

// Frames first_seq..last_seq of a robot whose probabilities `source` produced
// (RobotInfo.probabilities_sources in admin.proto).
struct ProbabilitiesSourceRun {
  std::string source;
  uint64_t first_seq = 0;
  uint64_t last_seq = 0;
  uint64_t frames = 0;
};

struct RobotInfo {
  std::string robot_id;
  std::string map_id;
  RobotRole role = RobotRole::kUnspecified;
  uint64_t last_durable_seq = 0;
  bool connected = false;
  std::vector<ProbabilitiesSourceRun> probabilities_sources;  // oldest first
};

// An axis-aligned box in the map frame [m]; min <= max on every axis.
struct BoxMap {
  double min_x_m = 0.0, min_y_m = 0.0, min_z_m = 0.0;
  double max_x_m = 0.0, max_y_m = 0.0, max_z_m = 0.0;
};

struct RegionQuery {
  std::string map_id;
  BoxMap box_map;
  uint32_t lod = 0;              // 0 = full resolution; at most 8
  float min_reflectance = 0.f;   // in [0, 1]
  std::vector<DynamicType> types;  // empty: every type (only cells with hits when given)
  uint32_t max_cells = 0;        // per answer; 0: the server's limit
  std::string page_token;        // empty: the first page; else a Region::next_page_token
};

struct Region {
  uint64_t map_version = 0;
  double cell_size_m = 0.0;
  std::vector<PackedCell> cells;
  bool truncated = false;        // more cells follow: ask again with next_page_token
  std::string next_page_token;   // set when truncated
};

struct CostmapQuery {
  std::string map_id;
  double min_x_m = 0.0, min_y_m = 0.0, max_x_m = 0.0, max_y_m = 0.0;  // map frame
  double z_min_m = 0.0, z_max_m = 0.0;
  double resolution_m = 0.0;  // 0: the map's voxel size
};

// A row-major 2D grid: cell (i, j) is at index j * width + i (i along map x, j along map y).
struct Costmap {
  uint64_t map_version = 0;
  double origin_x_m = 0.0;  // map-frame corner (min x, min y) of cell (0, 0)
  double origin_y_m = 0.0;
  double resolution_m = 0.0;
  uint32_t width = 0;
  uint32_t height = 0;
  std::vector<uint8_t> occupancy;      // percent 0..100, kCostmapUnknown where unobserved
  // mapserver.v1.DynamicType numbers: 0 free or unknown, 1 static, 2 movable, 3 moving.
  std::vector<uint8_t> dominant_type;
};
inline constexpr uint8_t kCostmapUnknown = 255;

enum class PoseSource { kUnspecified = 0, kProvided = 1, kLocalized = 2, kOdometry = 3, kRegistered = 4 };
std::string_view PoseSourceName(PoseSource source);

struct Pose {
  std::string robot_id;
  std::string map_id;
  double timestamp_s = 0.0;
  uint64_t seq = 0;
  Transform3d T_map_base = Transform3d::Identity();
  Transform3d T_map_sensor = Transform3d::Identity();
  std::vector<double> covariance_x_y_yaw;  // 9 values row-major, or empty
  PoseSource source = PoseSource::kUnspecified;
  Geodetic base_geodetic;
  bool converged = false;
};

struct BlockChange {
  int32_t bx = 0, by = 0, bz = 0;
  uint64_t version = 0;
  double cell_size_m = 0.0;
  std::vector<PackedCell> cells;  // empty when the block was cleared
};

enum class ExportFormat { kOctomapBt = 1, kOctomapOt = 2, kPly = 3 };
// "bt", "ot", "ply"; and back.
std::string_view ExportFormatName(ExportFormat format);
std::optional<ExportFormat> ParseExportFormat(std::string_view name);

struct ExportResult {
  uint64_t bytes_written = 0;
  uint64_t map_version = 0;
};

class IngestSession;

class MapClient {
 public:
  // A client for the server at `target` ("host:port", or any gRPC target such as
  // "dns:///host:port"). Does not contact the server (gRPC connects on the first call and
  // reconnects as needed), so it fails only for bad arguments: INVALID_ARGUMENT naming
  // `target` or `timeout_s`.
  static StatusOr<MapClient> Connect(const std::string& target, const ClientOptions& options = {});

  MapClient(MapClient&&) noexcept;
  MapClient& operator=(MapClient&&) noexcept;
  ~MapClient();

  // The health of `service` ("" for the server as a whole, or e.g.
  // "mapserver.v1.IngestService"). A service the server does not know is kServiceUnknown (the
  // protocol's NOT_FOUND). Errors: UNAVAILABLE when the server cannot be reached,
  // DEADLINE_EXCEEDED after timeout_s, others as the server answered.
  StatusOr<HealthState> Health(const std::string& service = "") const;

  // AdminService. Errors: the server's code and message (e.g. ALREADY_EXISTS, NOT_FOUND), or
  // UNAVAILABLE / DEADLINE_EXCEEDED as for Health.
  StatusOr<MapInfo> CreateMap(const MapSpec& spec) const;
  StatusOr<std::vector<MapInfo>> ListMaps() const;
  Status DeleteMap(const std::string& map_id) const;
  // The robot's bearer token.
  StatusOr<std::string> RegisterRobot(const std::string& robot_id, const std::string& map_id,
                                      RobotRole role) const;
  // A new bearer token for the robot; its old token stops working and its open ingest session
  // ends (UNAUTHENTICATED at its next frame, or CANCELLED when idle and UNAUTHENTICATED when it
  // reconnects with the old token).
  StatusOr<std::string> RotateRobotToken(const std::string& robot_id, const std::string& map_id) const;
  // Ends the robot's registration: its token stops working; what it sent stays in the map.
  Status RevokeRobot(const std::string& robot_id, const std::string& map_id) const;
  // `map_id` empty lists the robots of every map.
  StatusOr<std::vector<RobotInfo>> ListRobots(const std::string& map_id = "") const;

  // MapService. GetRegion is one answer (at most the server's cell limit; `truncated` and a
  // token for the rest) and decodes the packed cells (DATA_LOSS when their size is
  // inconsistent). ForEachRegionPage follows the tokens, calling `page` per answer until it
  // returns false or the box is done; GetWholeRegion gathers every page into one Region (its
  // map_version is the first page's).
  StatusOr<Region> GetRegion(const RegionQuery& query) const;
  Status ForEachRegionPage(const RegionQuery& query, const std::function<bool(const Region& page)>& page) const;
  StatusOr<Region> GetWholeRegion(const RegionQuery& query) const;
  // The whole grid: the bands of rows the server answers in are stacked into one. INTERNAL when
  // the grids' sizes do not match width * height or the bands do not stack.
  StatusOr<Costmap> GetCostmap(const CostmapQuery& query) const;
  // Calls `on_change` for each BlockChange (first those after `since_version`, then live ones)
  // until it returns false, the server ends the stream or the stream fails. No deadline: it
  // runs as long as the callback wants. Returns OK when the callback stopped it or the server
  // ended it cleanly.
  Status StreamChanges(const std::string& map_id, uint64_t since_version,
                       const std::function<bool(const BlockChange&)>& on_change) const;
  // Writes the exported map to `out_path` (replaced; removed again on failure). No deadline (a
  // large map takes long). Errors: UNAVAILABLE when the file cannot be written; the server's.
  StatusOr<ExportResult> ExportMap(const std::string& map_id, ExportFormat format,
                                   const std::string& out_path) const;

  // LocalizationService. `timestamp_s` absent: the latest pose.
  StatusOr<Pose> GetPose(const std::string& robot_id,
                         std::optional<double> timestamp_s = std::nullopt) const;

  // Calls `on_pose` with the latest pose of each followed robot (`robot_ids`, empty: all), then
  // with every new one, until it returns false or the stream ends. No deadline. OK when the
  // callback stopped it or the server ended it cleanly.
  Status StreamPoses(const std::vector<std::string>& robot_ids,
                     const std::function<bool(const Pose&)>& on_pose) const;

  const std::string& target() const;
  const ClientOptions& options() const;

 private:
  friend class IngestSession;
  struct Impl;
  explicit MapClient(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

}  // namespace mapserver::client
