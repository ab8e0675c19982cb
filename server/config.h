// The server's typed configuration: defaults in place, loaded from a JSON file (comments
// allowed), then command-line overrides, validated once at start-up.
//
// Every key of the file is a field below, named by its path (`grpc.port`). An unknown key at
// any level, a value of the wrong type or out of range, or a duplicate key is an error whose
// message starts with the full key, e.g. "grpc.port: expected integer in [0, 65535], got 70000".
// Nothing is ever fixed up silently. `deploy/mapserver.example.json` documents every key.
// Thread-safety: value types and pure functions.
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "server/core/dynamics/estimators.h"
#include "common/status.h"

namespace mapserver {

enum class LogLevel { kTrace, kDebug, kInfo, kWarn, kError, kCritical, kOff };

// "trace", "debug", "info", "warn", "error", "critical", "off".
std::string_view LogLevelName(LogLevel level);

struct GrpcConfig {
  // Address to listen on; "0.0.0.0" or "::" for every interface.
  std::string listen_address = "127.0.0.1";
  // TCP port; 0 picks a free one (the bound port is printed at start-up).
  int port = 50051;
  // Largest message received or sent [bytes]; ScanFrames of limits.max_points_per_frame points
  // (16 bytes each, plus 2 per ring index) must fit.
  int max_message_bytes = 64 * 1024 * 1024;
  // On SIGTERM/SIGINT, calls still running after this long are cancelled [s].
  double shutdown_grace_s = 5.0;
};

// The HTTP front is event-driven (server/http/http_server.h): connections cost no thread; the
// limits below keep idle, slow or hostile clients from exhausting it.
struct HttpConfig {
  std::string listen_address = "127.0.0.1";
  // TCP port; 0 picks a free one.
  int port = 8080;
  // Worker threads answering API requests (queries run there; health probes do not wait).
  int threads = 8;
  // Threads running the connections' I/O.
  int io_threads = 2;
  // Requests waiting for a worker beyond this are answered 503 at once.
  int max_queued_requests = 1024;
  // A request's header must arrive within this of the connection's start [s]; its body within
  // body_timeout_s; an idle kept-alive connection is closed after keep_alive_timeout_s; an
  // answer the client does not read within write_timeout_s ends the connection.
  double header_timeout_s = 10.0;
  double body_timeout_s = 30.0;
  double keep_alive_timeout_s = 15.0;
  double write_timeout_s = 30.0;
  // Larger request headers get 431 [bytes].
  int max_header_bytes = 16 * 1024;
  // Larger request bodies (POST) are refused with 413 before they are read [bytes].
  int max_body_bytes = 1 << 20;
  // Open connections in all, from one client address, and that have not yet sent a request
  // with a valid token (at that limit the oldest idle one is closed for a newcomer).
  int max_connections = 10000;
  int max_connections_per_address = 1000;
  int max_unauthenticated_connections = 1000;
  // Event streams (/changes, /poses) open at once, in all and per bearer token (429 beyond).
  int max_streams = 1000;
  int max_streams_per_token = 64;
  // Folder of the web viewer's built files, served at `/`; "" = the viewer built with the
  // server (web/dist of the source tree). A missing folder only disables the viewer.
  std::string web_dir;
};

// Localization of frames without a pose on maps with an OSM road network (thesis ch. 3).
struct LocalizationConfig {
  // The road / non-road classifier of scans (OpenCV boosting, training/road); "" = the model
  // shipped with the server for the sensor's rows (dynamics.range_image.height): road_boost_16rows
  // for 16, road_boost.yml.gz otherwise (models/road of the source tree).
  std::string road_model;
  // Frames without a pose are registered against the map's own static cells (issue 20): a robot
  // that gave poses (or converged) is tracked in the map, one with no prior is searched for.
  bool scan_to_map = true;
  // The robots' scans are sweeps of a spinning LiDAR that were not motion-compensated (as
  // KITTI's): every scan is compensated with the robot's odometry before it is used.
  bool sweep_compensation = false;
  double sweep_period_s = 0.1;
};

// Who may do what (server/api/auth.h). Tokens are compared in constant time.
struct AuthConfig {
  // Off: every call is allowed (for closed test rigs only; the server warns at start-up).
  bool enabled = true;
  // The operator's token (everything, incl. AdminService); "" = the one in
  // <data_dir>/admin.token, generated at the first start.
  std::string admin_token;
  // Read-only tokens (viewers, planners): queries only. The one in <data_dir>/viewer.token
  // (generated at the first start) is always valid too.
  std::vector<std::string> viewer_tokens;
  // A robot's token reads its own map only (poses, regions, routes of that map); true lets it
  // read every map, as read-only viewer tokens do. It never ingests into or administers others.
  bool robot_tokens_read_all_maps = false;
};

// TLS for gRPC and HTTP; both files empty = plaintext.
struct TlsConfig {
  std::string cert_file;  // PEM certificate chain
  std::string key_file;   // PEM private key
};

struct LogConfig {
  LogLevel level = LogLevel::kInfo;
};

struct PipelineConfig {
  // At most this many threads integrate one frame into its map (ray tracing and the cell
  // updates); fewer while other frames are being estimated or integrated, so that the stages do
  // not compete for the same cores (CommitThreadsFor in ingest_hub.h). Each map estimates its
  // frames on `estimate_workers` threads and integrates them on another, overlapping.
  int workers = 2;
  // Threads that estimate one map's frames (pose, dynamics), in [0, 256]; 0 = one per core.
  // Each works on one robot at a time: a robot's frames are estimated in its order, the robots
  // of a map in parallel, and the map integrates them in scan-log order.
  int estimate_workers = 0;
  // Threads OpenCV uses inside one dynamics model evaluation (process-wide). Under a steady
  // stream every core is already busy with the pipeline's stages (one map's estimation overlaps
  // its integration), and splitting one inference over threads only adds overhead; more helps
  // the latency of a lightly loaded server.
  int inference_threads = 1;
  // Added to the nice value of the pipeline's threads (estimation, integration and the threads
  // they start; at most 19), in [0, 19]. Above 0, queries (regions, costmaps, poses, routes)
  // get the cores first while ingest keeps them busy, so reads keep their latency when robots
  // send more than the server integrates. A frame is acked when durable, before the pipeline;
  // an overloaded pipeline slows the robots through its 16-frame queue either way.
  int nice = 5;
};

struct LimitsConfig {
  // Larger ScanFrames are rejected (INVALID_ARGUMENT naming `point_count`).
  int max_points_per_frame = 500000;
  // Frames per second one robot stream may send; faster streams are slowed down (the session
  // stops reading until the rate is back under the limit), never dropped. Bursts of up to one
  // second's worth pass at once.
  double max_frames_per_s = 30.0;
  // Cells in one region answer at most (gRPC and HTTP); a larger answer is cut with a page
  // token for the rest. 2^18 cells: 8 MiB packed, ~40 MB JSON (written as it is read).
  int max_region_cells = 1 << 18;
  // Grid cells in one costmap answer at most; larger grids come in bands of whole rows.
  int max_costmap_cells = 1 << 20;
};

// Settings of maps created without them.
struct MapDefaultsConfig {
  // How new maps trace rays (mapping::RayTracing, map_config.h): "end_cell" traces the rays of a
  // scan that end in one cell as one bundle (~60 % fewer cell steps on KITTI scans, every hit
  // kept), "every_ray" each ray on its own as the thesis. Stored with each map; a map keeps the
  // setting it was created with.
  std::string ray_tracing = "end_cell";
  // Bytes the resident blocks of all maps may hold together; blocks beyond it are read from
  // the map store when integration or a query needs them, and clean ones (stored) are evicted,
  // least recently used first. 0 = half of the machine's memory (MemoryBudgetBytes). At least
  // the blocks changed within one flush interval must fit: a map over its budget flushes early.
  int64_t memory_budget_bytes = 0;
};

// maps.memory_budget_bytes resolved: `configured`, or for 0 half of the memory this process may
// use (physical memory, or the cgroup's limit when lower).
size_t MemoryBudgetBytes(int64_t configured);

struct RoutesConfig {
  // A route's start or goal farther than this from the nearest way of its mode is refused
  // (OUT_OF_RANGE naming start or goal) [m]; a request may ask for less.
  double max_snap_distance_m = 200.0;
};

struct StorageConfig {
  // Where the scan logs, map stores and robot registrations live: "rocksdb" (the embedded
  // database in data_dir, the default) or "jetstream" (a NATS JetStream server or cluster at
  // jetstream_url, shared by the nodes; no acknowledged-frames ledger).
  std::string engine = "rocksdb";
  std::string jetstream_url = "nats://127.0.0.1:4222";
  // Stream and bucket replicas on JetStream (3 on a 3-server cluster).
  int jetstream_replicas = 1;
  // Bytes a map's scan log may hold on JetStream (frames not yet flushed); beyond, frames are
  // refused (not acknowledged, the robots send them again) instead of older ones dropped.
  int64_t jetstream_max_log_bytes = int64_t{1} << 30;
  // A map's write lease on JetStream expires this long after its writer last renewed it (every
  // third of it); another node then takes the map over. Shorter: faster failover, more renewals.
  double jetstream_lease_ttl_s = 10.0;
  // How often a node that does not write a map brings its copy up to the store [s]. Each refresh
  // reads and decodes the blocks the writer flushed since: longer spares this node and JetStream
  // that work for maps it seldom answers, and its answers reflect an older map version.
  double cluster_refresh_interval_s = 1.0;
  // This node's name in the leases ("" = host:pid); unique per running process.
  std::string node_id;
  // Period of the background flush of changed map blocks to storage [s]; the scan log is
  // trimmed after each flush, and recovery replays at most this much of it.
  double flush_interval_s = 5.0;
  // What the database does with a damaged write-ahead log at start (storage::WalRecovery):
  // "point_in_time" replays up to the damage and drops the rest (the acknowledged-frames
  // ledger then says which acknowledged frames were lost), "absolute_consistency" refuses to
  // open, "tolerate_corrupted_tail" drops only a torn last record.
  std::string wal_recovery = "point_in_time";
  // Acknowledged frames found missing at start: "report" (log, /readyz detail, metric,
  // DATA_LOSS to the robot's next session, then serve) or "refuse" (do not start).
  std::string on_lost_frames = "report";
};

struct ServerConfig {
  // Where maps, scan logs and registrations are stored; created when missing.
  std::string data_dir = "./var";
  GrpcConfig grpc;
  HttpConfig http;
  LogConfig log;
  PipelineConfig pipeline;
  LimitsConfig limits;
  StorageConfig storage;
  MapDefaultsConfig maps;
  RoutesConfig routes;
  LocalizationConfig localization;
  AuthConfig auth;
  TlsConfig tls;
  // Per-point dynamic-object probabilities of every ingested scan (estimator and models).
  dynamics::DynamicsConfig dynamics;
};

// Command-line values that replace those of the file; unset ones leave it alone. Kept as wide
// types so that an out-of-range value reaches validation instead of being truncated.
struct ConfigOverrides {
  std::optional<std::string> data_dir;   // --data-dir
  std::optional<int64_t> grpc_port;      // --grpc-port
  std::optional<int64_t> http_port;      // --http-port
  std::optional<std::string> log_level;  // --log-level
};

// Applies the JSON document `json_text` on top of `*config` (keys absent from the document keep
// their values). INVALID_ARGUMENT naming the key on any error; `*config` is then unspecified.
Status ApplyConfigJson(std::string_view json_text, ServerConfig* config);

// Applies `overrides` on top of `*config`, validated like the file's values.
Status ApplyConfigOverrides(const ConfigOverrides& overrides, ServerConfig* config);

// Checks every field's range and the relations between fields (e.g. gRPC and HTTP on the same
// port). LoadServerConfig already does this; for configs built in code.
Status ValidateServerConfig(const ServerConfig& config);

// Defaults, then the file at `path` (when given: NOT_FOUND when unreadable, INVALID_ARGUMENT
// for bad content, the message prefixed with the path), then `overrides`; validated.
StatusOr<ServerConfig> LoadServerConfig(const std::optional<std::string>& path,
                                        const ConfigOverrides& overrides);

// The config as a JSON document with every key (for logging the effective configuration).
std::string ServerConfigToJson(const ServerConfig& config, int indent = -1);

// Every key path, e.g. {"data_dir", "grpc.listen_address", ...}, in schema order.
std::vector<std::string> ServerConfigKeys();

}  // namespace mapserver
