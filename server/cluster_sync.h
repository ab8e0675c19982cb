// Cluster mode (storage.engine jetstream: the nodes share the scan logs and the map store;
// DESIGN §8): which node integrates each map, and how the other nodes keep serving it.
//
// Per map, one node is the writer: it holds the map's write lease (MapStore::ClaimWriter), and
// integrates every frame of the map's log in log order, its own robots' and those other nodes
// appended (IngestHub::FillFromLog, every fill period), and flushes the blocks. Every other
// node is a reader: it appends its robots' frames to the log and acknowledges them as durable,
// integrates nothing, and keeps its copy of the map current from the store every claim period
// (MapRuntime::RefreshFromStore), so region, costmap and change answers on any node reflect the
// map as last flushed, with that version in the answer.
//
// Every claim period each map is claimed again: a reader whose map's writer stopped renewing
// the lease (died, paused, cut off) takes it once it expires, refreshes the map from the store,
// restores the robots' checkpoints and replays the log after the stored applied position
// through the same pipeline (IngestHub::TakeOver): the map continues exactly as the old writer
// would have continued it. Before anything else it rewrites the map's counters under its own
// lease epoch: every batch checks the counters' epoch first, so an old writer that was only
// paused can store nothing more (blocks the new writer has not written yet included). A writer that finds its lease lost (or taken again under a new
// epoch) becomes a reader when it has nothing unflushed; otherwise its copy holds frames no
// store has, and `on_lost_writer` is called (the server exits so that its supervisor restarts
// it: it then comes back as a reader).
//
// Maps created on other nodes are loaded as readers (MapRuntime::LoadNewMaps) and robot
// registrations read again (MapRuntime::RefreshRobots) every claim period.
//
// Thread-safety: Start/Stop from one thread; counters() from any.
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
#include <string>
#include <thread>

#include "common/status.h"
#include "server/ingest_hub.h"
#include "server/map_runtime.h"

namespace mapserver {

struct ClusterSyncOptions {
  // How often the writer looks for frames other nodes appended [s].
  double fill_period_s = 0.05;
  // How often every map is claimed, readers refreshed and new maps and robots loaded [s].
  double claim_period_s = 1.0;
  // How often a reader's copy of a map is brought up to the store, at claims [s].
  double refresh_period_s = 1.0;
  // A map whose lease this node lost with frames integrated but not flushed (see above).
  std::function<void(const std::string& map_id)> on_lost_writer;
};

struct ClusterSyncCounters {
  uint64_t lease_takeovers = 0;  // maps this node became the writer of after another node
  uint64_t leases_lost = 0;      // maps this node stopped writing
  uint64_t frames_from_log = 0;  // frames the writer read back from the log (other nodes', and its own
                                 // read before their append's `done` came)
  uint64_t refreshes = 0;        // reader copies brought up to the store
  uint64_t errors = 0;           // failed claims, refreshes and fills (logged)
};

// One map as this node saw it at its last claim (for /metrics).
struct ClusterMapStatus {
  bool writer = false;
  std::string holder;                // the writer's node id
  storage::LogPosition log_last_position = 0;
  // The writer: the last position its pipeline took for integration; a reader: the position
  // the stored map (its copy) has applied.
  storage::LogPosition applied_position = 0;
  std::optional<uint64_t> log_bytes;  // what the map's log holds, where the engine says
  uint64_t lag_frames() const { return log_last_position > applied_position ? log_last_position - applied_position : 0; }
};

class ClusterSync {
 public:
  ClusterSync(MapRuntime& runtime, IngestHub& hub, ClusterSyncOptions options);
  ~ClusterSync();  // Stop()s
  ClusterSync(const ClusterSync&) = delete;
  ClusterSync& operator=(const ClusterSync&) = delete;

  // Before the log replay at start: claims every map; those another node writes become readers
  // (MapRuntime::ReplayScanLogs skips them). The store's errors.
  Status ClaimAll();
  // The background thread (fills, claims, refreshes). Idempotent.
  void Start();
  // Joins it. Idempotent.
  void Stop();

  ClusterSyncCounters counters() const;
  // By map id, as of the last claim period.
  std::map<std::string, ClusterMapStatus> map_status() const;

 private:
  using Clock = std::chrono::steady_clock;
  void Run();
  void FillWriters();
  void ClaimAndRefresh();
  // One map's claim, the role change it implies, and the map's status after it.
  StatusOr<ClusterMapStatus> Claim(const std::shared_ptr<MapHandle>& map);
  StatusOr<storage::WriterClaim> ClaimRole(const std::shared_ptr<MapHandle>& map);
  Status TakeOver(const std::shared_ptr<MapHandle>& map, uint64_t epoch);
  // Rewrites the map's counters as stored, under this node's lease epoch (UNAVAILABLE when
  // the store answers counters older than this node's copy).
  Status StampCounters(MapHandle& map);

  MapRuntime& runtime_;
  IngestHub& hub_;
  const ClusterSyncOptions options_;
  std::map<std::string, Clock::time_point> refreshed_;  // maps read here -> last refresh; the thread's own
  std::map<std::string, uint64_t> epochs_;  // maps written here -> lease epoch; the thread's own

  mutable std::mutex mutex_;
  std::condition_variable wake_;
  bool stopping_ = false;  // guarded by mutex_
  ClusterSyncCounters counters_;  // guarded by mutex_
  std::map<std::string, ClusterMapStatus> status_;  // guarded by mutex_
  std::thread thread_;
};

}  // namespace mapserver
