// Between the ingest sessions and the maps (DESIGN §2): every durable frame of a map is
// estimated (pose, dynamics) by one of the map's estimate workers, each robot's frames in that
// robot's order and the robots in parallel, then integrated into the MultiClassMap in scan-log
// order by the map's integrator thread, so recovery by replaying the log rebuilds exactly the
// same map; the latest poses of every robot are kept for GetPose / StreamPoses and the sessions.
//
// Flow control: each map holds at most `max_pending_frames` durable but not yet integrated
// frames; sessions wait (WaitForRoom) before reading the next frame, so a slow pipeline slows
// the robots' streams down through gRPC flow control. Nothing durable is ever dropped: frames
// not integrated at shutdown are replayed from the log at the next start.
//
// Thread-safety: every public method may be called from any thread.
#pragma once

#include <atomic>
#include <chrono>
#include <condition_variable>
#include <deque>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <set>
#include <string>
#include <thread>
#include <vector>

#include "mapserver/v1/admin.pb.h"
#include "mapserver/v1/common.pb.h"
#include "mapserver/v1/ingest.pb.h"
#include "server/map_runtime.h"
#include "server/pipeline_metrics.h"
#include "server/pipeline/robot_pipeline.h"

namespace mapserver {

struct IngestHubOptions {
  dynamics::DynamicsConfig dynamics;
  // Set when dynamics.map_evidence is on: the fusion every frame gets before it is integrated.
  std::shared_ptr<const mapping::MapEvidenceModel> map_evidence;
  pipeline::FrameLimits limits;
  size_t max_pending_frames = 16;  // per map
  // Threads that estimate one map's frames, one robot each at a time (0 = UsableCores()). One
  // robot's frames are estimated one after another whatever the count (its motion history).
  int estimate_workers = 0;
  // At most this many threads integrate one frame (CommitThreadsFor says how many it gets).
  int commit_threads = 1;
  // Added to the nice value of the estimation and integration threads (0 = unchanged; see
  // PipelineConfig::nice).
  int thread_nice = 0;
  size_t pose_history = 600;       // per robot, for GetPose at a time
  // The road / non-road classifier of scans for localization on maps with a road network
  // ("" = none: frames without a pose on such maps fall back to odometry).
  std::string road_model_path;
  // Frames without a pose registered against the map's static cells (pipeline::MapLocalization).
  bool scan_to_map = true;
  pipeline::SweepCompensation sweep;
  // Tests: called on the estimate worker right before it estimates a robot's frame.
  std::function<void(const std::string& robot_id, uint64_t seq)> before_estimate;
};

// A pose of a robot after one of its frames was integrated.
struct RobotPose {
  std::string robot_id;
  std::string map_id;
  uint64_t seq = 0;
  double timestamp_s = 0.0;
  pipeline::FramePose pose;
  // Latitude/longitude of the base (the map's projection); nullopt while the map has no origin.
  std::optional<localization::GeoPoint> base_geodetic;
  // What produced the frame's probabilities (pipeline::FrameResult); after a restart, the last
  // source run's of the restored checkpoint ("" when it has none: a checkpoint from before the
  // runs).
  std::string probabilities_source;
};

v1::PoseEstimate PoseToProto(const RobotPose& p);
// Adds `runs` to `robot`'s probabilities_sources.
void SourceRunsToProto(const std::vector<pipeline::SourceRun>& runs, v1::RobotInfo* robot);

class IngestHub;

// The cores this process may run on (its CPU affinity, e.g. under taskset), at least 1.
int UsableCores();

// Threads for one frame's integration: up to `configured`, but no more than the cores that the
// `busy_stages` other running stages (estimations and integrations of any map) leave free, and at
// least 1. On 2 cores a map whose next frame is being estimated integrates on one thread: the
// second would only compete with the estimation (mapbench fleet, 1 robot: 9.3-9.5 vs 8.7-9.0
// frames/s, CPU per frame 196-197 vs 208-213 ms, two interleaved pairs).
int CommitThreadsFor(int configured, int hardware_threads, int busy_stages);

// Exact recovery: after each frame's estimation the hub keeps the robot's pipeline state
// (RobotPipeline::State, cheap: the estimator history shares its parts) with the frame's log
// position and pose; a flush stores, with the map's counters, each robot's state as of the
// applied position (CheckpointSource), and a restart restores it (RestoreCheckpoints) before
// replaying the log after that position, so the replayed frames are estimated with the history
// they had live: the recovered map equals a clean run cell by cell, with any estimator. The
// latest pose of each robot comes back the same way (GetPose answers after a restart).
class IngestHub : public CheckpointSource {
 public:
  using PoseListener = std::function<void(const RobotPose&)>;

  IngestHub(MapRuntime& runtime, IngestHubOptions options);
  ~IngestHub();  // Stop()s
  IngestHub(const IngestHub&) = delete;
  IngestHub& operator=(const IngestHub&) = delete;

  // The runtime's replay hook: integrates one logged frame synchronously (recovery, before
  // serving).
  Status ReplayRecord(MapHandle& map, const storage::LogRecord& record);

  // Prepares the map's estimate workers and integrator before a session appends to its log
  // (they start at the log's next position). Idempotent.
  Status PrepareMap(const std::shared_ptr<MapHandle>& map);
  // Called from the scan log's `done` callback of a durable, new frame: queues it for its map's
  // integrator. Never blocks. False when it was not queued: another node writes the map, or the
  // position was queued already (in cluster mode, by FillFromLog).
  bool Enqueue(const std::shared_ptr<MapHandle>& map, storage::LogPosition position, std::string robot_id,
               std::shared_ptr<const pipeline::IngestFrame> frame);
  // Blocks while the map has max_pending_frames queued, until `give_up()` (checked every 100 ms)
  // or Stop.
  void WaitForRoom(const std::string& map_id, const std::function<bool()>& give_up);
  size_t pending(const std::string& map_id) const;
  // The map's pipeline latencies and counters since this hub started (nullopt for a map it has
  // not seen a frame of).
  std::optional<PipelineMetricsSnapshot> Metrics(const std::string& map_id) const;

  // Poses. Latest (or the latest at or before `timestamp_s`) of a robot; NOT_FOUND naming the
  // robot when none.
  StatusOr<RobotPose> GetPose(const std::string& robot_id, std::optional<double> timestamp_s) const;
  // The last `max_poses` poses of a robot, oldest first (empty when none).
  std::vector<RobotPose> PoseHistory(const std::string& robot_id, size_t max_poses) const;
  // Which sources produced the probabilities of a robot's frames (pipeline::SourceRun), oldest
  // first, as of its latest estimated frame; after a restart as of its stored checkpoint, then
  // the replayed and new frames. Empty for a robot without frames on that map (robot ids are
  // per map).
  std::vector<pipeline::SourceRun> ProbabilitiesSources(const std::string& map_id, const std::string& robot_id) const;
  // Every new pose of every robot is passed to `listener` (from an integrator thread) until the
  // returned id is removed.
  uint64_t AddPoseListener(PoseListener listener);
  void RemovePoseListener(uint64_t id);

  // Stops the estimate and integrator threads (queued frames stay in the log). Idempotent. The checkpoints
  // stay: the runtime's last flush still asks for them.
  void Stop();

  // --- Cluster mode (a scan log shared by nodes; server/cluster_sync.h). A map whose writer is
  // another node (MapHandle::writer() false) is only appended to here: Enqueue drops its frames,
  // the writer integrates them from the log. ---
  // The writer's side: queues the logged frames after the last one queued that this node did not
  // append itself (or whose `done` has not come yet), up to max_pending_frames. Returns how many
  // it queued (frames appended here and queued already are not counted).
  StatusOr<size_t> FillFromLog(const std::shared_ptr<MapHandle>& map);
  // The last log position the map's pipeline took for integration (0 before any).
  storage::LogPosition taken_position(const std::string& map_id) const;
  // This node became the map's writer, the map being as stored at log position `applied`: the
  // robots continue from their stored checkpoints and the frames after `applied` are queued by
  // FillFromLog. Called while nothing of the map is queued or being estimated (it was a reader).
  Status TakeOver(const std::shared_ptr<MapHandle>& map, storage::LogPosition applied,
                  const std::vector<storage::RobotCheckpoint>& stored);

  // Restores the map's robots from their stored checkpoints (MapStore::Checkpoints) before the
  // log is replayed: their pipelines continue from there and their latest poses are served.
  // A checkpoint that does not decode is skipped with an error log (that robot starts afresh).
  void RestoreCheckpoints(const std::shared_ptr<MapHandle>& map, const std::vector<storage::RobotCheckpoint>& stored);

  // CheckpointSource.
  void BeginFlush(const std::string& map_id) override;
  void EndFlush(const std::string& map_id) override;
  std::vector<std::pair<storage::LogPosition, storage::RobotCheckpoint>> CheckpointsAt(
      const std::string& map_id, storage::LogPosition applied) override;
  void CheckpointsStored(const std::string& map_id,
                         const std::vector<std::pair<storage::LogPosition, std::string>>& robots) override;

 private:
  using Clock = std::chrono::steady_clock;
  struct Pending {
    storage::LogPosition position;
    std::string robot_id;
    std::shared_ptr<const pipeline::IngestFrame> frame;
    Clock::time_point durable_at;
  };
  // A frame past estimation, waiting for its map commit (`prepared` empty: the estimation
  // failed and the frame is skipped).
  struct Prepared {
    storage::LogPosition position;
    std::string robot_id;
    std::shared_ptr<const pipeline::IngestFrame> frame;
    std::optional<pipeline::PreparedFrame> prepared;
    Clock::time_point durable_at;
  };
  // Two stages per map. `workers` resolve poses and estimate the dynamics: each takes the first
  // frame in log order whose earlier positions have all arrived and whose robot has no earlier
  // frame waiting or being estimated (NextToEstimate), so a robot's frames are estimated in its
  // order while the robots' frames are estimated in parallel. `committer` integrates them into
  // the map strictly in log order, reports them and publishes the poses. At most
  // workers + kMaxPrepared frames of a map are estimated or wait for their commit at any time.
  // A robot's pipeline state after the frame at `position`, with that frame's pose.
  struct Checkpoint {
    storage::LogPosition position = 0;
    uint64_t seq = 0;
    double timestamp_s = 0.0;
    pipeline::PipelineState state;
  };
  struct RobotCheckpoints {
    std::deque<Checkpoint> recent;        // by position
    storage::LogPosition stored = 0;      // position of the stored one (0: none or from before)
    std::vector<pipeline::SourceRun> sources;  // as of the robot's latest estimated frame
  };
  struct MapQueue {
    std::shared_ptr<MapHandle> map;
    // Guarded by checkpoints_mutex: the workers add, the committer prunes, the flusher reads.
    std::mutex checkpoints_mutex;
    std::map<std::string, RobotCheckpoints> checkpoints;
    int flush_pins = 0;
    storage::LogPosition last_reported = 0;  // the highest position reported to the runtime
    // Guarded by mutex_:
    std::map<storage::LogPosition, Pending> queue;  // arrived, not yet taken by a worker
    storage::LogPosition arrived_below = 1;         // every position below it has arrived
    std::set<std::string> estimating;               // robots a worker estimates a frame of now
    std::map<storage::LogPosition, Prepared> prepared;
    storage::LogPosition next_commit = 1;           // integrated strictly in log order
    // Guarded by robots_mutex (the map entry; a robot's pipeline is used by one worker at a time).
    std::mutex robots_mutex;
    std::map<std::string, std::unique_ptr<pipeline::RobotPipeline>> robots;
    std::unique_ptr<PipelineMetrics> metrics = std::make_unique<PipelineMetrics>();
    std::vector<std::thread> workers;
    std::thread committer;
  };
  static constexpr size_t kMaxPrepared = 2;

  // `replayed`: the map's answers kept beside the frame when it was first resolved (null: none).
  Status Integrate(MapQueue& q, storage::LogPosition position, const std::string& robot_id,
                   const pipeline::IngestFrame& frame, const pipeline::MapAnswers* replayed = nullptr);
  // The two stages of a frame, each timed into the map's metrics (every path that integrates
  // goes through them: the two stage threads and recovery). The commit first keeps the map's
  // answers of the frame's pose beside it in the scan log (PreparedFrame::map_answers_to_keep).
  StatusOr<pipeline::PreparedFrame> TimedPrepare(MapQueue& q, pipeline::RobotPipeline& robot,
                                                 const pipeline::IngestFrame& frame,
                                                 const pipeline::MapAnswers* replayed = nullptr);
  pipeline::FrameResult TimedCommit(MapQueue& q, storage::LogPosition position, pipeline::PreparedFrame prepared,
                                    const pipeline::IngestFrame& frame);
  void RunWorker(MapQueue* q);
  void RunCommitter(MapQueue* q);
  // The queued frame a worker may estimate next (see MapQueue), or queue.end(). mutex_ held.
  std::map<storage::LogPosition, Pending>::iterator NextToEstimate(MapQueue& q);
  // Moves the frontiers of a map to `position` + 1 when below (a frame replayed at recovery).
  static void AdvancePast(MapQueue& q, storage::LogPosition position);
  // The robot's pipeline (created at its first frame). The caller is the only one using it now
  // (the worker estimating the robot's frame, or recovery).
  StatusOr<pipeline::RobotPipeline*> PipelineFor(MapQueue& q, const std::string& robot_id);
  // Reports an integrated frame and publishes its pose.
  void Finish(MapQueue& q, storage::LogPosition position, const std::string& robot_id,
              const pipeline::IngestFrame& frame, const pipeline::FrameResult& result);
  // After a frame's estimation (a worker or recovery): its robot's state.
  void KeepCheckpoint(MapQueue& q, storage::LogPosition position, const std::string& robot_id,
                      const pipeline::IngestFrame& frame, pipeline::PipelineState state);
  MapQueue* FindQueue(const std::string& map_id);  // mutex_ held
  StatusOr<MapQueue*> QueueFor(const std::shared_ptr<MapHandle>& map);  // mutex_ held
  void PublishPose(const RobotPose& pose);

  // The road classifier, loaded at the first map with a road network (null when it cannot be).
  std::shared_ptr<const localization::RoadClassifier> RoadClassifierLocked();  // mutex_ held

  MapRuntime& runtime_;
  const IngestHubOptions options_;
  const int estimate_workers_;  // options_.estimate_workers resolved (0 -> UsableCores())
  std::shared_ptr<const localization::RoadClassifier> road_classifier_;
  bool road_classifier_tried_ = false;

  // Stages (TimedPrepare / TimedCommit) running now, across maps.
  std::atomic<int> busy_stages_{0};

  mutable std::mutex mutex_;
  std::condition_variable changed_;  // queue content or room changed
  std::map<std::string, std::unique_ptr<MapQueue>> maps_;
  bool stopping_ = false;

  mutable std::mutex poses_mutex_;
  std::map<std::string, std::deque<RobotPose>> poses_;  // by robot id, oldest first
  std::map<uint64_t, PoseListener> listeners_;
  uint64_t next_listener_ = 1;
};

}  // namespace mapserver
