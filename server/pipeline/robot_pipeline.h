// The per-frame pipeline of one robot (DESIGN §2): dynamics estimator -> pose -> map integration.
// One RobotPipeline per robot stream: it owns the robot's dynamics estimator (whose motion prior
// keeps that robot's history) and its pose tracker. The map is shared by every robot of a map and
// is safe to integrate into concurrently (MultiClassMap).
// Thread-safety: Process is not reentrant for one RobotPipeline; call it for one robot's frames in
// order (the ingest session does).
#pragma once

#include <memory>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "server/core/dynamics/estimators.h"
#include "server/core/localization/distance_field.h"
#include "server/core/localization/geo_projection.h"
#include "server/core/localization/particle_filter.h"
#include "server/core/localization/road_classifier.h"
#include "server/core/mapping/map_evidence.h"
#include "server/core/mapping/multi_class_map.h"
#include "server/core/registration/map_localizer.h"
#include "server/pipeline/ingest_frame.h"

namespace mapserver::pipeline {

// kRegistered: the scan registered against the map's own static cells (issue 20).
enum class PoseSource { kProvided, kLocalized, kOdometry, kRegistered };

struct FramePose {
  Transform3d T_map_base = Transform3d::Identity();
  Transform3d T_map_sensor = Transform3d::Identity();
  PoseSource source = PoseSource::kOdometry;
  // kLocalized, kRegistered: covariance of (x, y, yaw) of T_map_base, and whether the filter
  // (the relocalization) has converged.
  std::optional<Eigen::Matrix3d> covariance_x_y_yaw;
  bool converged = true;
  bool operator==(const FramePose&) const;  // every field, bit for bit
};

// A registration's outcome as the pose tracker uses it.
struct RegisteredFix {
  Transform3d T_map_sensor = Transform3d::Identity();
  Eigen::Matrix3d covariance_x_y_yaw = Eigen::Matrix3d::Zero();  // of T_map_base's x, y, yaw
  double structure_inlier_fraction = 0.0;
  bool operator==(const RegisteredFix&) const;  // every field, bit for bit
};

// What a frame's pose took from state that a replay cannot rebuild. Registration reads a map
// that other frames are being integrated into at the same moment (the next frame is prepared
// while this one is integrated), so the same frame registers a little differently a moment
// later; the road filter's particles are not part of a robot's checkpoint (a restored robot
// starts a new filter). The ingest hub keeps these answers beside the frame in the scan log
// (ScanLog::PutNote), and a replay after a restart resolves each frame from them: the pose it
// had, and so the map it made. Each field is set when the tracker asked that question for the
// frame.
struct MapAnswers {
  std::optional<bool> holds_something;              // the map's Bounds: whether it held anything
  std::optional<std::optional<RegisteredFix>> tracked;  // Track: its fix, or nullopt when it did not hold
  std::optional<std::optional<RegisteredFix>> found;    // Search: its best candidate, or none
  double ambiguity = 0.0;                            // of the search (GlobalSearch::ambiguity)
  // The road filter's pose (PoseSource kLocalized, with its covariance and converged flag).
  std::optional<FramePose> localized;
  bool empty() const { return !holds_something && !tracked && !found && !localized; }
  bool operator==(const MapAnswers&) const = default;
};
// A versioned binary form, and back (DATA_LOSS naming what is malformed).
std::string EncodeMapAnswers(const MapAnswers& answers);
StatusOr<MapAnswers> DecodeMapAnswers(std::string_view bytes);

// What a robot needs to be localized on its map's road network (thesis ch. 3): the vehicle
// distance field and the road / non-road classifier of scans. Both null: no localization.
struct RoadLocalization {
  std::shared_ptr<const localization::DistanceField> field;
  std::shared_ptr<const localization::RoadClassifier> classifier;
  // The map's projection, for GNSS fixes.
  std::optional<localization::GeoProjection> projection;
  localization::ParticleFilterOptions filter;
  // A robot that gave map poses before and stops: the filter starts around the odometry-chained
  // pose with this spread.
  double handover_sigma_xy_m = 2.0;
  double handover_sigma_yaw_rad = 0.05;
  // A GNSS fix starts the filter in a circle of max(this, 3 sigma of the fix) around it.
  double gnss_min_radius_m = 20.0;
};

// What a robot needs to be localized in its map's own 3D map (issue 20): the map's static part
// and the registration's options. `map` null: none.
struct MapLocalization {
  std::shared_ptr<const registration::StaticMapView> map;
  registration::MapLocalizerOptions options;
  // The map's projection, for GNSS fixes.
  std::optional<localization::GeoProjection> projection;
  // A robot with no prior: a global search's best candidate is taken when the second fits at
  // most this well relative to it, and is converged once it has been tracked this many frames
  // in a row (the search's frame the first).
  double max_ambiguity = 0.9;
  int confirm_frames = 3;
  // A search that found nothing is tried again after this many frames (a search reads the map
  // around the area and scores tens of thousands of poses).
  int search_every_frames = 10;
  // A GNSS fix: the search covers the square of half-side max(this, 3 sigma) around it.
  double gnss_min_radius_m = 20.0;
  // A frame the server estimates is estimated before it is registered (at the pose the odometry
  // predicts), so that its movable and moving points are left out of the registration as a
  // robot's own estimate leaves them out. False: registered first with all its points, and
  // estimated at the registered pose (for comparisons).
  bool estimate_before_registration = true;
};

// Motion compensation of a robot's scans (registration/deskew.h), from its odometry between
// consecutive frames: for robots that send the sweeps of a spinning LiDAR as they were taken.
// Off: the robot sends compensated scans (or per-point times the server does not read).
struct SweepCompensation {
  bool enabled = false;
  double period_s = 0.1;  // the LiDAR's sweep period
  // Frames further apart than this many periods are left as they are (a gap: the motion
  // between them says little about the sweep's).
  double max_gap_periods = 3.0;
};

// The odometry and time of a robot's previous frame, what CompensateSweep needs.
struct PreviousOdometry {
  Transform3d T_odom_sensor = Transform3d::Identity();
  double timestamp_s = 0.0;
};

// `frame`'s points compensated for the sensor's motion between `previous` and it, at the same
// velocity over one sweep; unchanged without a previous frame, across a gap, or when off.
// Returns whether it compensated.
bool CompensateSweep(const SweepCompensation& compensation, const std::optional<PreviousOdometry>& previous,
                     IngestFrame* frame);

// The map pose of each frame:
// 1. the provided T_map_sensor when the frame has one;
// 2. on a map with a road network: the particle filter of thesis ch. 3 (road-classified scan
//    against the OSM distance field, odometry as motion model). It starts around the last known
//    pose chained by odometry when the robot gave poses before, else in a circle around the
//    frame's GNSS fix, else anywhere in the road field's extent (the network's bounding box and
//    margin; particles near roads and along them, KLD-sampled, localization/particle_filter.h). The
//    pose's x, y, yaw come from the filter, z, roll and pitch from the odometry chain;
//    PoseSource kLocalized with covariance and the converged flag;
// 3. otherwise the odometry chained from the last known map pose through the odometry frame's
//    pose in the map, T_map_odom = T_map_base(last known) * inv(T_odom_base(last known)). A robot
//    that never gave a pose maps in its odometry frame (T_map_odom = identity).
// With map localization (MapLocalization, issue 20), before 2 and 3: a robot whose map pose is
// known (provided before, converged on the roads or registered) has the odometry-chained pose
// corrected by registering the scan against the map's static cells (PoseSource kRegistered);
// where the map does not cover the scan or the registration does not hold, 2 or 3 follow. A
// robot with no known pose on a map that holds something is searched for in the map (around its
// GNSS fix when it has one), and its pose is kRegistered but not converged until the search's
// candidate has held confirm_frames frames; a robot on a map that holds nothing (and has no
// roads) maps in its odometry frame, and is then tracked in it.
// The road filter is deterministic (seeded by the first localized frame's seq), but its particles
// are not in the checkpoint, and registration reads a map that is being integrated into: a replay
// takes both answers from those kept beside each frame (MapAnswers), so it repeats the poses.
// What a PoseTracker carries from frame to frame, but its particle filter.
struct PoseTrackerState {
  Transform3d T_map_odom = Transform3d::Identity();
  bool had_map_pose = false;
  std::optional<FramePose> last;
  std::optional<Transform3d> last_T_odom_base;
  // Relocalization in the map: the last search's candidate and the frames it has held, whether
  // a search was made and the frames since the last one.
  std::optional<Transform3d> candidate_T_map_odom;
  int candidate_frames = 0;
  bool searched = false;
  int frames_since_search = 0;
};

class PoseTracker {
 public:
  explicit PoseTracker(RoadLocalization roads = {}, MapLocalization map = {});
  PoseTrackerState State() const {
    return {T_map_odom_,           had_map_pose_,     last_,    last_T_odom_base_,
            candidate_T_map_odom_, candidate_frames_, searched_, frames_since_search_};
  }
  // Continues from `state`. The particle filter is not part of it: a robot localized on the
  // road network starts a new filter at its next frame without a pose, around the restored
  // pose chained by odometry (as after a provided pose).
  void Restore(const PoseTrackerState& state);
  // Errors: those of the localizer and the road classifier (INVALID_ARGUMENT naming the field).
  // `replayed`: the map's answers for this frame when it was first resolved; the questions they
  // answer are not asked of the map again (those they lack are). `probabilities`: the frame's
  // per-point probabilities where the frame carries none (the server's estimate), for the
  // registration to leave movable and moving points out.
  StatusOr<FramePose> Resolve(const IngestFrame& frame, const MapAnswers* replayed = nullptr,
                              const DynamicProbabilitiesPerPoint* probabilities = nullptr);
  // The pose Resolve starts from before it asks the map or the road filter: the provided one,
  // else the odometry chained from the last known pose.
  Transform3d PredictedMapSensor(const IngestFrame& frame) const {
    return frame.T_map_sensor ? *frame.T_map_sensor : T_map_odom_ * frame.T_odom_base * frame.T_base_sensor;
  }
  bool estimates_before_registration() const { return registers() && map_.estimate_before_registration; }
  // What the last Resolve asked of the map and was answered (from `replayed` or the map), and
  // whether the map itself answered any of it.
  const MapAnswers& last_answers() const { return answers_; }
  bool last_answers_asked_map() const { return asked_map_; }
  const std::optional<FramePose>& last() const { return last_; }
  bool localizes() const { return roads_.field != nullptr && roads_.classifier != nullptr; }
  bool registers() const { return map_localizer_ != nullptr; }

 private:
  StatusOr<FramePose> Localize(const IngestFrame& frame, const Transform3d& T_map_base_odometry);
  // The registered pose for a robot whose map pose is known; nullopt where it does not hold.
  std::optional<FramePose> TrackInMap(const IngestFrame& frame, const Transform3d& T_map_base_predicted);
  // One frame of relocalization of a robot with no known pose; nullopt while it has no candidate.
  std::optional<FramePose> RelocalizeInMap(const IngestFrame& frame);
  // The map's answers, from the replayed ones where they have them (recorded in answers_).
  std::optional<RegisteredFix> AskTrack(const IngestFrame& frame, const Transform3d& T_map_sensor_predicted);
  bool AskHoldsSomething();
  std::optional<RegisteredFix> AskSearch(const IngestFrame& frame, double* ambiguity);
  StatusOr<FramePose> AskRoads(const IngestFrame& frame, const Transform3d& T_map_base_odometry);
  // Whether the robot's map pose is known (registration may track it).
  bool KnowsMapPose() const {
    return had_map_pose_ || (last_ && last_->source == PoseSource::kLocalized && last_->converged);
  }

  RoadLocalization roads_;
  Transform3d T_map_odom_ = Transform3d::Identity();
  bool had_map_pose_ = false;
  std::optional<FramePose> last_;
  std::unique_ptr<localization::Localizer> localizer_;  // started at the first frame without a pose
  std::optional<Transform3d> last_T_odom_base_;         // odometry of the previous localized frame
  MapLocalization map_;
  std::unique_ptr<registration::MapLocalizer> map_localizer_;
  // Relocalization: the candidate T_map_odom of the last search and the frames it has held.
  std::optional<Transform3d> candidate_T_map_odom_;
  int candidate_frames_ = 0;
  bool searched_ = false;
  int frames_since_search_ = 0;
  // The frame being resolved: its replayed answers (null: none), the probabilities its
  // registration reads and the answers it got.
  const MapAnswers* replayed_ = nullptr;
  const DynamicProbabilitiesPerPoint* probabilities_ = nullptr;
  MapAnswers answers_;
  bool asked_map_ = false;
};

struct FrameResult {
  FramePose pose;
  // False for a localized or registered frame whose pose has not converged: it is not put into
  // the map (a wrong pose would smear it), only its pose is reported.
  bool integrated = true;
  mapping::IntegrationStats integration;
  dynamics::DynamicsStageTimes dynamics_times;
  // What produced the frame's probabilities: "robot:<ScanFrame.probabilities_source>" for a frame
  // estimated on the robot (the server's estimator skipped), else the server estimator's Name().
  std::string probabilities_source;
};

// A frame whose pose and per-point probabilities are known, waiting to be put into the map (the
// two halves of Process, so that the next frame's estimation overlaps this one's integration).
struct PreparedFrame {
  FrameResult result;  // pose, dynamics times, integrated = whether Commit will integrate it
  DynamicProbabilitiesPerPoint probabilities;
  // With SweepCompensation: the frame's points compensated (what the pose and the
  // probabilities were computed from, and what Commit integrates).
  std::optional<std::vector<PointXYZI>> compensated_points_sensor;
  // What the pose took from the map when the map itself answered (not only replayed answers):
  // to be kept beside the frame in the scan log before it is integrated.
  std::optional<MapAnswers> map_answers_to_keep;
};

// The second half of RobotPipeline::Process: integrates `prepared` (of `frame`) into `map` when
// it is to be integrated; returns its result. With `map_evidence`, the frame's probabilities are
// first fused with the evidence of `map` at its points (mapping::ReadMapEvidence, before this
// frame is in it).
FrameResult CommitPreparedFrame(PreparedFrame prepared, const IngestFrame& frame, mapping::MultiClassMap& map,
                                int commit_threads = 1, const mapping::MapEvidenceModel* map_evidence = nullptr);

// Consecutive frames of a robot whose probabilities one source produced (FrameResult::
// probabilities_source), by ScanFrame.seq: the durable record of which estimator labelled
// which frames (audits, retraining). It travels in the robot's checkpoint, stored with the map.
struct SourceRun {
  std::string source;
  uint64_t first_seq = 0;
  uint64_t last_seq = 0;
  uint64_t frames = 0;
  bool operator==(const SourceRun&) const = default;
};
// A robot keeps its newest kMaxSourceRuns runs (a source changes when the server's estimator is
// reconfigured or the robot starts or stops estimating itself).
inline constexpr size_t kMaxSourceRuns = 32;
// `runs` after a frame `seq` from `source`: the last run grows, or a new one starts (the oldest
// dropped beyond kMaxSourceRuns).
void AddToSourceRuns(const std::string& source, uint64_t seq, std::vector<SourceRun>* runs);

// What a robot's pipeline carries from frame to frame: the estimator's history, the pose
// tracker's state and the sources of its frames' probabilities. Cheap to copy (the history
// shares its parts).
struct PipelineState {
  dynamics::EstimatorHistory history;
  PoseTrackerState poses;
  std::vector<SourceRun> sources;
};
// A versioned binary form, and back (DATA_LOSS naming what is malformed).
std::string EncodePipelineState(const PipelineState& state);
StatusOr<PipelineState> DecodePipelineState(std::string_view bytes);

class RobotPipeline {
 public:
  // Builds the robot's estimator. With `map_evidence`, Process fuses each frame with the map
  // before integrating it, and every frame's probabilities source ends in "+map" (the caller of
  // CommitPreparedFrame passes the same model). Errors: those of MakeDynamicsEstimator.
  static StatusOr<std::unique_ptr<RobotPipeline>> Create(
      std::string robot_id, const dynamics::DynamicsConfig& config, RoadLocalization roads = {},
      std::shared_ptr<const mapping::MapEvidenceModel> map_evidence = nullptr, MapLocalization map = {},
      SweepCompensation sweep = {});

  // Estimates the per-point probabilities, resolves the pose and integrates the frame into `map`
  // (the commit uses `commit_threads`). Errors: INTERNAL from the estimator.
  StatusOr<FrameResult> Process(const IngestFrame& frame, mapping::MultiClassMap& map, int commit_threads = 1);
  // The first half: resolves the pose and estimates the probabilities (in frame order per robot;
  // does not write the map). `replayed`: see PoseTracker::Resolve.
  StatusOr<PreparedFrame> Prepare(const IngestFrame& frame, const MapAnswers* replayed = nullptr);

  const std::string& robot_id() const { return robot_id_; }
  const PoseTracker& poses() const { return poses_; }
  // The state after the frames prepared so far, and back (exact recovery: a pipeline restored
  // from another's State() prepares the next frames as that one would).
  PipelineState State() const { return {estimator_->History(), poses_.State(), sources_}; }
  void Restore(PipelineState state);

 private:
  RobotPipeline(std::string robot_id, std::unique_ptr<dynamics::DynamicsEstimator> estimator,
                RoadLocalization roads, std::shared_ptr<const mapping::MapEvidenceModel> map_evidence,
                MapLocalization map, SweepCompensation sweep)
      : robot_id_(std::move(robot_id)),
        estimator_(std::move(estimator)),
        map_evidence_(std::move(map_evidence)),
        poses_(std::move(roads), std::move(map)),
        sweep_(sweep) {}
  std::string robot_id_;
  std::unique_ptr<dynamics::DynamicsEstimator> estimator_;
  std::shared_ptr<const mapping::MapEvidenceModel> map_evidence_;
  PoseTracker poses_;
  std::vector<SourceRun> sources_;
  SweepCompensation sweep_;
  std::optional<PreviousOdometry> previous_;  // not part of the state: a restored robot's next frame is left as it is
};

}  // namespace mapserver::pipeline
