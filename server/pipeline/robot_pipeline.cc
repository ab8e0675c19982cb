#include "server/pipeline/robot_pipeline.h"

#include "server/core/registration/deskew.h"

#include <bit>
#include <string>
#include <string_view>

namespace mapserver::pipeline {

namespace {

// The planar motion of the base between two odometry poses, in the first base frame.
localization::OdometryDelta PlanarDelta(const Transform3d& T_odom_base0, const Transform3d& T_odom_base1) {
  const Transform3d T_base0_base1 = T_odom_base0.inverse() * T_odom_base1;
  return {T_base0_base1.translation().x(), T_base0_base1.translation().y(), YawRad(T_base0_base1)};
}

// `T` with its x, y and yaw replaced by `planar` (z, roll and pitch kept).
Transform3d WithPlanarPose(const Transform3d& T, const localization::Pose2d& planar) {
  const double dyaw = planar.yaw_rad - YawRad(T);
  Transform3d out = T;
  out.linear() = Eigen::AngleAxisd(dyaw, Eigen::Vector3d::UnitZ()).toRotationMatrix() * T.linear();
  out.translation().x() = planar.x_m;
  out.translation().y() = planar.y_m;
  return out;
}

}  // namespace

PoseTracker::PoseTracker(RoadLocalization roads, MapLocalization map) : roads_(std::move(roads)), map_(std::move(map)) {
  if (map_.map != nullptr) map_localizer_ = std::make_unique<registration::MapLocalizer>(map_.map, map_.options);
}

StatusOr<FramePose> PoseTracker::Resolve(const IngestFrame& frame, const MapAnswers* replayed,
                                         const DynamicProbabilitiesPerPoint* probabilities) {
  replayed_ = replayed;
  probabilities_ = probabilities != nullptr && frame.probabilities.empty() ? probabilities : &frame.probabilities;
  answers_ = {};
  asked_map_ = false;
  FramePose pose;
  if (frame.T_map_sensor) {
    pose.T_map_sensor = *frame.T_map_sensor;
    pose.T_map_base = pose.T_map_sensor * frame.T_base_sensor.inverse();
    pose.source = PoseSource::kProvided;
    T_map_odom_ = pose.T_map_base * frame.T_odom_base.inverse();
    had_map_pose_ = true;
    localizer_.reset();  // a later frame without a pose starts again from this one
    last_T_odom_base_.reset();
    candidate_T_map_odom_.reset();
  } else {
    pose.T_map_base = T_map_odom_ * frame.T_odom_base;
    pose.source = PoseSource::kOdometry;
    std::optional<FramePose> in_map;
    if (registers()) in_map = KnowsMapPose() ? TrackInMap(frame, pose.T_map_base) : RelocalizeInMap(frame);
    if (in_map) {
      pose = *in_map;
      if (pose.converged) {
        T_map_odom_ = pose.T_map_base * frame.T_odom_base.inverse();
        had_map_pose_ = true;
        // Where registration stops holding, the road filter starts again around the last
        // registered pose chained by odometry.
        localizer_.reset();
        last_T_odom_base_.reset();
      }
    } else if (localizes()) {
      StatusOr<FramePose> localized = AskRoads(frame, pose.T_map_base);
      if (!localized.ok()) return localized.status();
      pose = *localized;
      // Odometry continues from the localized pose.
      T_map_odom_ = pose.T_map_base * frame.T_odom_base.inverse();
    } else if (registers() && !KnowsMapPose()) {
      pose.converged = false;  // searched for in a map that holds something, not found yet
    }
    pose.T_map_sensor = pose.T_map_base * frame.T_base_sensor;
  }
  last_ = pose;
  return pose;
}

namespace {

// The covariance of (x, y, yaw) in the map of a registration whose covariance is of the
// sensor-frame perturbation (translation, rotation) of T_map_sensor.
Eigen::Matrix3d PlanarCovariance(const Transform3d& T_map_sensor, const Eigen::Matrix<double, 6, 6>& covariance) {
  const Eigen::Matrix3d R = T_map_sensor.linear();
  Eigen::Matrix<double, 3, 6> A = Eigen::Matrix<double, 3, 6>::Zero();
  A.block<1, 3>(0, 0) = R.row(0);
  A.block<1, 3>(1, 0) = R.row(1);
  A.block<1, 3>(2, 3) = R.row(2);
  return A * covariance * A.transpose();
}

RegisteredFix FixOf(const registration::MapRegistration& r) {
  return {r.T_map_sensor, PlanarCovariance(r.T_map_sensor, r.icp.covariance), r.structure_inlier_fraction};
}

FramePose RegisteredPose(const RegisteredFix& r, const Transform3d& T_base_sensor, bool converged) {
  FramePose pose;
  pose.source = PoseSource::kRegistered;
  pose.T_map_sensor = r.T_map_sensor;
  pose.T_map_base = r.T_map_sensor * T_base_sensor.inverse();
  pose.covariance_x_y_yaw = r.covariance_x_y_yaw;
  pose.converged = converged;
  return pose;
}

}  // namespace

std::optional<RegisteredFix> PoseTracker::AskTrack(const IngestFrame& frame, const Transform3d& T_map_sensor_predicted) {
  if (replayed_ != nullptr && replayed_->tracked) {
    answers_.tracked = *replayed_->tracked;
  } else {
    asked_map_ = true;
    StatusOr<registration::MapRegistration> tracked =
        map_localizer_->Track(frame.points_sensor, *probabilities_, T_map_sensor_predicted);
    answers_.tracked = tracked.ok() ? std::optional<RegisteredFix>(FixOf(*tracked)) : std::nullopt;
  }
  return *answers_.tracked;
}

bool PoseTracker::AskHoldsSomething() {
  if (replayed_ != nullptr && replayed_->holds_something) {
    answers_.holds_something = *replayed_->holds_something;
  } else {
    asked_map_ = true;
    answers_.holds_something = map_.map->Bounds().has_value();
  }
  return *answers_.holds_something;
}

std::optional<RegisteredFix> PoseTracker::AskSearch(const IngestFrame& frame, double* ambiguity) {
  if (replayed_ != nullptr && replayed_->found) {
    answers_.found = *replayed_->found;
    answers_.ambiguity = replayed_->ambiguity;
  } else {
    asked_map_ = true;
    std::optional<Eigen::AlignedBox2d> area;
    if (frame.gnss && map_.projection) {
      const Eigen::Vector2d fix_map = map_.projection->ToMap2d(frame.gnss->lat_deg, frame.gnss->lon_deg);
      const double half = std::max(map_.gnss_min_radius_m, 3.0 * frame.gnss->horizontal_stddev_m);
      area = Eigen::AlignedBox2d(fix_map - Eigen::Vector2d(half, half), fix_map + Eigen::Vector2d(half, half));
    }
    // Roll and pitch from the odometry (its frame's z taken as up).
    const Eigen::Matrix3d R_odom_sensor = (frame.T_odom_base * frame.T_base_sensor).linear();
    StatusOr<registration::GlobalSearch> searched =
        map_localizer_->Search(frame.points_sensor, *probabilities_, R_odom_sensor, area);
    answers_.found = std::nullopt;
    answers_.ambiguity = 0.0;
    if (searched.ok() && !searched->ranked.empty()) {
      answers_.found = FixOf(searched->ranked[0]);
      answers_.ambiguity = searched->ambiguity;
    }
  }
  *ambiguity = answers_.ambiguity;
  return *answers_.found;
}

StatusOr<FramePose> PoseTracker::AskRoads(const IngestFrame& frame, const Transform3d& T_map_base_odometry) {
  if (replayed_ != nullptr && replayed_->localized) {
    // The filter's answer of the first run; the filter itself is not run (a live frame after the
    // replay starts a new one, as after a restore).
    answers_.localized = *replayed_->localized;
    localizer_.reset();
    last_T_odom_base_ = frame.T_odom_base;
    return *answers_.localized;
  }
  asked_map_ = true;
  StatusOr<FramePose> localized = Localize(frame, T_map_base_odometry);
  if (localized.ok()) answers_.localized = *localized;
  return localized;
}

std::optional<FramePose> PoseTracker::TrackInMap(const IngestFrame& frame, const Transform3d& T_map_base_predicted) {
  const std::optional<RegisteredFix> tracked = AskTrack(frame, T_map_base_predicted * frame.T_base_sensor);
  if (!tracked) return std::nullopt;
  return RegisteredPose(*tracked, frame.T_base_sensor, true);
}

std::optional<FramePose> PoseTracker::RelocalizeInMap(const IngestFrame& frame) {
  if (candidate_T_map_odom_) {
    const Transform3d predicted = *candidate_T_map_odom_ * frame.T_odom_base * frame.T_base_sensor;
    const std::optional<RegisteredFix> tracked = AskTrack(frame, predicted);
    if (tracked) {
      ++candidate_frames_;
      FramePose pose = RegisteredPose(*tracked, frame.T_base_sensor, candidate_frames_ >= map_.confirm_frames);
      candidate_T_map_odom_ = pose.T_map_base * frame.T_odom_base.inverse();
      return pose;
    }
    candidate_T_map_odom_.reset();  // it did not hold: search again
    frames_since_search_ = 0;
    return std::nullopt;
  }
  if (!AskHoldsSomething()) {
    // The map holds nothing: without roads to localize on, the robot maps in its odometry
    // frame and is tracked in it from now on.
    if (!localizes()) had_map_pose_ = true;
    return std::nullopt;
  }
  if (searched_ && frames_since_search_ < map_.search_every_frames) {
    ++frames_since_search_;
    return std::nullopt;
  }
  searched_ = true;
  frames_since_search_ = 0;
  double ambiguity = 0.0;
  const std::optional<RegisteredFix> best = AskSearch(frame, &ambiguity);
  if (!best) return std::nullopt;
  if (best->structure_inlier_fraction < map_.options.min_inlier_fraction || ambiguity > map_.max_ambiguity) {
    return std::nullopt;
  }
  candidate_frames_ = 1;
  FramePose pose = RegisteredPose(*best, frame.T_base_sensor, candidate_frames_ >= map_.confirm_frames);
  candidate_T_map_odom_ = pose.T_map_base * frame.T_odom_base.inverse();
  return pose;
}

StatusOr<FramePose> PoseTracker::Localize(const IngestFrame& frame, const Transform3d& T_map_base_odometry) {
  if (localizer_ == nullptr) {
    auto created = localization::MakeLocalizer(localization::LocalizerMethod::kRoadClassification, roads_.field,
                                               roads_.filter);
    if (!created.ok()) return created.status();
    localizer_ = std::move(*created);
    localization::LocalizerInit init;
    init.seed = frame.seq;
    if (had_map_pose_) {
      init.mode = localization::InitMode::kTracking;
      init.pose = {T_map_base_odometry.translation().x(), T_map_base_odometry.translation().y(),
                   YawRad(T_map_base_odometry)};
      init.sigma_xy_m = roads_.handover_sigma_xy_m;
      init.sigma_yaw_rad = roads_.handover_sigma_yaw_rad;
    } else if (frame.gnss && roads_.projection) {
      init.mode = localization::InitMode::kGlobal;  // a fix has no heading
      const Eigen::Vector2d fix_map = roads_.projection->ToMap2d(frame.gnss->lat_deg, frame.gnss->lon_deg);
      init.pose = {fix_map.x(), fix_map.y(), 0.0};
      init.radius_m = std::max(roads_.gnss_min_radius_m, 3.0 * frame.gnss->horizontal_stddev_m);
    } else {
      // No prior at all: anywhere on the map's roads (the field covers the network and a margin).
      init.mode = localization::InitMode::kGlobal;
      const Eigen::AlignedBox2d extent = roads_.field->ExtentMap();
      init.area_map = {extent.min().x(), extent.min().y(), extent.max().x(), extent.max().y()};
    }
    MAPSERVER_RETURN_IF_ERROR(localizer_->Init(init));
  } else if (last_T_odom_base_) {
    MAPSERVER_RETURN_IF_ERROR(localizer_->Predict(PlanarDelta(*last_T_odom_base_, frame.T_odom_base)));
  }
  last_T_odom_base_ = frame.T_odom_base;
  auto grid = roads_.classifier->Classify(frame.points_sensor, frame.T_base_sensor, frame.timestamp_s);
  if (!grid.ok()) return grid.status();
  if (!grid->cells.empty()) MAPSERVER_RETURN_IF_ERROR(localizer_->Update(*grid));
  auto estimate = localizer_->Estimate();
  if (!estimate.ok()) return estimate.status();
  FramePose pose;
  pose.source = PoseSource::kLocalized;
  pose.T_map_base = WithPlanarPose(T_map_base_odometry, estimate->T_map_base);
  pose.covariance_x_y_yaw = estimate->covariance;
  pose.converged = estimate->converged;
  return pose;
}

void PoseTracker::Restore(const PoseTrackerState& state) {
  T_map_odom_ = state.T_map_odom;
  had_map_pose_ = state.had_map_pose;
  last_ = state.last;
  last_T_odom_base_ = state.last_T_odom_base;
  localizer_.reset();
  candidate_T_map_odom_ = state.candidate_T_map_odom;
  candidate_frames_ = state.candidate_frames;
  searched_ = state.searched;
  frames_since_search_ = state.frames_since_search;
}

void RobotPipeline::Restore(PipelineState state) {
  estimator_->RestoreHistory(std::move(state.history));
  poses_.Restore(state.poses);
  sources_ = std::move(state.sources);
}

void AddToSourceRuns(const std::string& source, uint64_t seq, std::vector<SourceRun>* runs) {
  if (!runs->empty() && runs->back().source == source) {
    runs->back().last_seq = seq;
    ++runs->back().frames;
    return;
  }
  runs->push_back(SourceRun{source, seq, seq, 1});
  if (runs->size() > kMaxSourceRuns) runs->erase(runs->begin());
}

namespace {

// PS3 = PS2 followed by the relocalization's state; PS2 = PS1 followed by the source runs. Older
// states still decode, without what they lack.
constexpr char kStateMagic[] = "PS3";
constexpr char kStateMagicWithoutRelocalization[] = "PS2";
constexpr char kStateMagicWithoutSources[] = "PS1";
// A run's source name is at most this long (what ScanFrame.probabilities_source allows, with
// the "robot:" prefix, or an estimator name).
constexpr uint64_t kMaxSourceBytes = 256;

void PutU64(uint64_t v, std::string* out) {
  for (int i = 0; i < 8; ++i) out->push_back(static_cast<char>((v >> (8 * i)) & 0xffu));
}
void PutF64(double v, std::string* out) { PutU64(std::bit_cast<uint64_t>(v), out); }
void PutTransform(const Transform3d& T, std::string* out) {
  for (int row = 0; row < 3; ++row) {
    for (int col = 0; col < 4; ++col) PutF64(T.matrix()(row, col), out);
  }
}

class StateReader {
 public:
  explicit StateReader(std::string_view bytes) : bytes_(bytes) {}
  bool U64(uint64_t* v) {
    if (at_ + 8 > bytes_.size()) return false;
    *v = 0;
    for (size_t i = 0; i < 8; ++i) *v |= static_cast<uint64_t>(static_cast<unsigned char>(bytes_[at_ + i])) << (8 * i);
    at_ += 8;
    return true;
  }
  bool F64(double* v) {
    uint64_t bits = 0;
    if (!U64(&bits)) return false;
    *v = std::bit_cast<double>(bits);
    return true;
  }
  bool Transform(Transform3d* T) {
    Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
    for (int row = 0; row < 3; ++row) {
      for (int col = 0; col < 4; ++col) {
        if (!F64(&m(row, col))) return false;
      }
    }
    T->matrix() = m;
    return true;
  }
  bool Bytes(size_t n, std::string_view* out) {
    if (n > bytes_.size() - at_) return false;
    *out = bytes_.substr(at_, n);
    at_ += n;
    return true;
  }
  bool Magic(std::string_view magic) {
    if (bytes_.substr(at_, magic.size()) != magic) return false;
    at_ += magic.size();
    return true;
  }
  bool Matrix3(Eigen::Matrix3d* m) {
    for (int i = 0; i < 9; ++i) {
      if (!F64(&(*m)(i / 3, i % 3))) return false;
    }
    return true;
  }
  bool done() const { return at_ == bytes_.size(); }

 private:
  std::string_view bytes_;
  size_t at_ = 0;
};

void PutMatrix3(const Eigen::Matrix3d& m, std::string* out) {
  for (int i = 0; i < 9; ++i) PutF64(m(i / 3, i % 3), out);
}

void PutFramePose(const FramePose& pose, std::string* out) {
  PutTransform(pose.T_map_base, out);
  PutTransform(pose.T_map_sensor, out);
  PutU64(static_cast<uint64_t>(pose.source), out);
  PutU64(pose.covariance_x_y_yaw.has_value() ? 1 : 0, out);
  if (pose.covariance_x_y_yaw) PutMatrix3(*pose.covariance_x_y_yaw, out);
  PutU64(pose.converged ? 1 : 0, out);
}

// False when the bytes are no FramePose.
bool ReadFramePose(StateReader& in, FramePose* pose) {
  uint64_t source = 0, has_covariance = 0, converged = 0;
  if (!in.Transform(&pose->T_map_base) || !in.Transform(&pose->T_map_sensor) || !in.U64(&source) || source > 3 ||
      !in.U64(&has_covariance) || has_covariance > 1) {
    return false;
  }
  pose->source = static_cast<PoseSource>(source);
  pose->covariance_x_y_yaw.reset();
  if (has_covariance == 1) {
    Eigen::Matrix3d c;
    if (!in.Matrix3(&c)) return false;
    pose->covariance_x_y_yaw = c;
  }
  if (!in.U64(&converged) || converged > 1) return false;
  pose->converged = converged == 1;
  return true;
}

}  // namespace

bool FramePose::operator==(const FramePose& other) const {
  return T_map_base.matrix() == other.T_map_base.matrix() && T_map_sensor.matrix() == other.T_map_sensor.matrix() &&
         source == other.source && covariance_x_y_yaw == other.covariance_x_y_yaw && converged == other.converged;
}

bool RegisteredFix::operator==(const RegisteredFix& other) const {
  return T_map_sensor.matrix() == other.T_map_sensor.matrix() && covariance_x_y_yaw == other.covariance_x_y_yaw &&
         structure_inlier_fraction == other.structure_inlier_fraction;
}

std::string EncodePipelineState(const PipelineState& state) {
  std::string out = kStateMagic;
  const std::string history = dynamics::EncodeEstimatorHistory(state.history);
  PutU64(history.size(), &out);
  out += history;
  const PoseTrackerState& p = state.poses;
  PutTransform(p.T_map_odom, &out);
  PutU64(p.had_map_pose ? 1 : 0, &out);
  PutU64(p.last.has_value() ? 1 : 0, &out);
  if (p.last) PutFramePose(*p.last, &out);
  PutU64(p.last_T_odom_base.has_value() ? 1 : 0, &out);
  if (p.last_T_odom_base) PutTransform(*p.last_T_odom_base, &out);
  PutU64(state.sources.size(), &out);
  for (const SourceRun& run : state.sources) {
    PutU64(run.source.size(), &out);
    out += run.source;
    PutU64(run.first_seq, &out);
    PutU64(run.last_seq, &out);
    PutU64(run.frames, &out);
  }
  PutU64(p.candidate_T_map_odom.has_value() ? 1 : 0, &out);
  if (p.candidate_T_map_odom) PutTransform(*p.candidate_T_map_odom, &out);
  PutU64(static_cast<uint64_t>(std::max(0, p.candidate_frames)), &out);
  PutU64(p.searched ? 1 : 0, &out);
  PutU64(static_cast<uint64_t>(std::max(0, p.frames_since_search)), &out);
  return out;
}

StatusOr<PipelineState> DecodePipelineState(std::string_view bytes) {
  const auto malformed = [](const char* what) {
    return DataLossError(std::string("pipeline state: malformed ") + what);
  };
  StateReader in(bytes);
  const bool with_relocalization = in.Magic(kStateMagic);
  const bool with_sources = with_relocalization || in.Magic(kStateMagicWithoutRelocalization);
  if (!with_sources && !in.Magic(kStateMagicWithoutSources)) return malformed("header (not a state of this version)");
  PipelineState state;
  uint64_t history_bytes = 0;
  std::string_view history;
  if (!in.U64(&history_bytes) || !in.Bytes(static_cast<size_t>(history_bytes), &history)) return malformed("history");
  auto decoded = dynamics::DecodeEstimatorHistory(history);
  if (!decoded.ok()) return decoded.status();
  state.history = std::move(*decoded);
  PoseTrackerState& p = state.poses;
  uint64_t flag = 0;
  if (!in.Transform(&p.T_map_odom) || !in.U64(&flag) || flag > 1) return malformed("odometry frame");
  p.had_map_pose = flag == 1;
  if (!in.U64(&flag) || flag > 1) return malformed("last pose flag");
  if (flag == 1) {
    FramePose pose;
    if (!ReadFramePose(in, &pose)) return malformed("last pose");
    p.last = pose;
  }
  if (!in.U64(&flag) || flag > 1) return malformed("odometry flag");
  if (flag == 1) {
    Transform3d T;
    if (!in.Transform(&T)) return malformed("last odometry");
    p.last_T_odom_base = T;
  }
  uint64_t runs = 0;
  if (with_sources && (!in.U64(&runs) || runs > kMaxSourceRuns)) return malformed("source run count");
  for (uint64_t i = 0; i < runs; ++i) {
    SourceRun run;
    uint64_t length = 0;
    std::string_view source;
    if (!in.U64(&length) || length == 0 || length > kMaxSourceBytes || !in.Bytes(static_cast<size_t>(length), &source) ||
        !in.U64(&run.first_seq) || !in.U64(&run.last_seq) || !in.U64(&run.frames) || run.first_seq > run.last_seq ||
        run.frames == 0 || run.frames > run.last_seq - run.first_seq + 1) {
      return malformed("source run");
    }
    run.source = std::string(source);
    state.sources.push_back(std::move(run));
  }
  if (with_relocalization) {
    // Counts beyond this are not a tracker's (a search is retried every few frames).
    constexpr uint64_t kMaxFrames = uint64_t{1} << 31;
    uint64_t candidate_frames = 0, searched = 0, since_search = 0;
    if (!in.U64(&flag) || flag > 1) return malformed("relocalization candidate flag");
    if (flag == 1) {
      Transform3d T;
      if (!in.Transform(&T)) return malformed("relocalization candidate");
      p.candidate_T_map_odom = T;
    }
    if (!in.U64(&candidate_frames) || candidate_frames >= kMaxFrames || !in.U64(&searched) || searched > 1 ||
        !in.U64(&since_search) || since_search >= kMaxFrames) {
      return malformed("relocalization counts");
    }
    p.candidate_frames = static_cast<int>(candidate_frames);
    p.searched = searched == 1;
    p.frames_since_search = static_cast<int>(since_search);
  }
  if (!in.done()) return malformed("end (trailing bytes)");
  return state;
}

namespace {

constexpr char kAnswersMagic[] = "MA1";
// Flag bits of an encoded MapAnswers.
constexpr uint64_t kAskedBounds = 1u << 0;
constexpr uint64_t kHoldsSomething = 1u << 1;
constexpr uint64_t kAskedTrack = 1u << 2;
constexpr uint64_t kTrackHeld = 1u << 3;
constexpr uint64_t kAskedSearch = 1u << 4;
constexpr uint64_t kSearchFound = 1u << 5;
constexpr uint64_t kLocalized = 1u << 6;
constexpr uint64_t kAllAnswerFlags = (1u << 7) - 1;

void PutFix(const RegisteredFix& fix, std::string* out) {
  PutTransform(fix.T_map_sensor, out);
  PutMatrix3(fix.covariance_x_y_yaw, out);
  PutF64(fix.structure_inlier_fraction, out);
}

bool ReadFix(StateReader& in, RegisteredFix* fix) {
  return in.Transform(&fix->T_map_sensor) && in.Matrix3(&fix->covariance_x_y_yaw) &&
         in.F64(&fix->structure_inlier_fraction);
}

}  // namespace

std::string EncodeMapAnswers(const MapAnswers& a) {
  std::string out = kAnswersMagic;
  uint64_t flags = 0;
  if (a.holds_something) flags |= kAskedBounds | (*a.holds_something ? kHoldsSomething : uint64_t{0});
  if (a.tracked) flags |= kAskedTrack | (a.tracked->has_value() ? kTrackHeld : uint64_t{0});
  if (a.found) flags |= kAskedSearch | (a.found->has_value() ? kSearchFound : uint64_t{0});
  if (a.localized) flags |= kLocalized;
  PutU64(flags, &out);
  if (a.tracked && *a.tracked) PutFix(**a.tracked, &out);
  if (a.found) {
    if (*a.found) PutFix(**a.found, &out);
    PutF64(a.ambiguity, &out);
  }
  if (a.localized) PutFramePose(*a.localized, &out);
  return out;
}

StatusOr<MapAnswers> DecodeMapAnswers(std::string_view bytes) {
  const auto malformed = [](const char* what) { return DataLossError(std::string("map answers: malformed ") + what); };
  StateReader in(bytes);
  if (!in.Magic(kAnswersMagic)) return malformed("header (not answers of this version)");
  uint64_t flags = 0;
  if (!in.U64(&flags) || (flags & ~kAllAnswerFlags) != 0) return malformed("flags");
  MapAnswers a;
  if ((flags & kAskedBounds) != 0) a.holds_something = (flags & kHoldsSomething) != 0;
  if ((flags & kAskedTrack) != 0) {
    a.tracked.emplace();
    if ((flags & kTrackHeld) != 0) {
      RegisteredFix fix;
      if (!ReadFix(in, &fix)) return malformed("tracked fix");
      *a.tracked = fix;
    }
  }
  if ((flags & kAskedSearch) != 0) {
    a.found.emplace();
    if ((flags & kSearchFound) != 0) {
      RegisteredFix fix;
      if (!ReadFix(in, &fix)) return malformed("search's best fix");
      *a.found = fix;
    }
    if (!in.F64(&a.ambiguity)) return malformed("search's ambiguity");
  }
  if ((flags & kLocalized) != 0) {
    FramePose pose;
    if (!ReadFramePose(in, &pose) || pose.source != PoseSource::kLocalized) return malformed("road filter's pose");
    a.localized = pose;
  }
  if (!in.done()) return malformed("end (trailing bytes)");
  return a;
}

StatusOr<std::unique_ptr<RobotPipeline>> RobotPipeline::Create(
    std::string robot_id, const dynamics::DynamicsConfig& config, RoadLocalization roads,
    std::shared_ptr<const mapping::MapEvidenceModel> map_evidence, MapLocalization map, SweepCompensation sweep) {
  StatusOr<std::unique_ptr<dynamics::DynamicsEstimator>> estimator = dynamics::MakeDynamicsEstimator(config);
  if (!estimator.ok()) return estimator.status();
  return std::unique_ptr<RobotPipeline>(new RobotPipeline(std::move(robot_id), std::move(*estimator), std::move(roads),
                                                          std::move(map_evidence), std::move(map), sweep));
}

bool CompensateSweep(const SweepCompensation& c, const std::optional<PreviousOdometry>& previous, IngestFrame* frame) {
  if (!c.enabled || !previous || c.period_s <= 0.0) return false;
  const double dt = frame->timestamp_s - previous->timestamp_s;
  if (dt <= 0.0 || dt > c.max_gap_periods * c.period_s) return false;
  const Transform3d T_odom_sensor = frame->T_odom_base * frame->T_base_sensor;
  const Transform3d motion = previous->T_odom_sensor.inverse() * T_odom_sensor;
  frame->points_sensor = registration::Deskew(frame->points_sensor, registration::ScaledMotion(motion, c.period_s / dt));
  return true;
}

StatusOr<PreparedFrame> RobotPipeline::Prepare(const IngestFrame& raw_frame, const MapAnswers* replayed) {
  PreparedFrame prepared;
  FrameResult& result = prepared.result;
  std::optional<IngestFrame> compensated;
  if (sweep_.enabled) {
    compensated = raw_frame;
    if (!CompensateSweep(sweep_, previous_, &*compensated)) compensated.reset();
    previous_ = PreviousOdometry{raw_frame.T_odom_base * raw_frame.T_base_sensor, raw_frame.timestamp_s};
  }
  const IngestFrame& frame = compensated ? *compensated : raw_frame;
  const auto estimate_at = [&](const Transform3d& T_map_sensor) -> Status {
    dynamics::DynamicsFrame dyn{frame.points_sensor, T_map_sensor, true, frame.timestamp_s, frame.rings};
    StatusOr<DynamicProbabilitiesPerPoint> probabilities = estimator_->Estimate(dyn);
    if (!probabilities.ok()) return probabilities.status();
    prepared.probabilities = std::move(*probabilities);
    result.dynamics_times = estimator_->last_stage_times();
    result.probabilities_source = estimator_->Name();
    return Status::Ok();
  };
  const bool estimated_on_robot = !frame.probabilities.empty();
  // A frame that may be registered is estimated first, at the predicted pose, so that the
  // registration leaves its movable and moving points out (the motion prior compares scans
  // through their poses in a fixed frame; the prediction differs from the registered pose by the
  // registration's correction, centimetres while tracking).
  const bool estimate_first = !estimated_on_robot && !frame.T_map_sensor && poses_.estimates_before_registration();
  if (estimate_first) MAPSERVER_RETURN_IF_ERROR(estimate_at(poses_.PredictedMapSensor(frame)));
  StatusOr<FramePose> pose = poses_.Resolve(frame, replayed, estimate_first ? &prepared.probabilities : nullptr);
  if (!pose.ok()) return pose.status();
  result.pose = *pose;
  if (poses_.last_answers_asked_map()) prepared.map_answers_to_keep = poses_.last_answers();
  if (estimated_on_robot) {
    // Estimated on the robot: the server's estimator is skipped (its motion history does not see
    // this frame).
    prepared.probabilities = frame.probabilities;
    result.probabilities_source = "robot:" + frame.probabilities_source;
  } else if (!estimate_first) {
    MAPSERVER_RETURN_IF_ERROR(estimate_at(result.pose.T_map_sensor));
  }
  if (compensated) prepared.compensated_points_sensor = std::move(compensated->points_sensor);  // read no more
  if (map_evidence_ != nullptr) result.probabilities_source += "+map";
  AddToSourceRuns(result.probabilities_source, frame.seq, &sources_);
  // The estimator saw an unconverged localized or registered scan (its motion history) but the
  // map does not.
  result.integrated = result.pose.converged;
  return prepared;
}

FrameResult CommitPreparedFrame(PreparedFrame prepared, const IngestFrame& frame, mapping::MultiClassMap& map,
                                int commit_threads, const mapping::MapEvidenceModel* map_evidence) {
  FrameResult result = std::move(prepared.result);
  if (!result.integrated) return result;
  const std::vector<PointXYZI>& points_sensor =
      prepared.compensated_points_sensor ? *prepared.compensated_points_sensor : frame.points_sensor;
  if (map_evidence != nullptr && map.scan_count() > 0) {
    const std::vector<mapping::MapEvidence> evidence = mapping::ReadMapEvidence(
        map, points_sensor, result.pose.T_map_sensor, map_evidence->free_radius_cells);
    mapping::FuseMapEvidence(*map_evidence, evidence, prepared.probabilities);
  }
  mapping::ScanInput input;
  input.points_sensor = points_sensor;
  input.probabilities = prepared.probabilities;
  input.T_map_sensor = result.pose.T_map_sensor;
  result.integration = map.Integrate(input, commit_threads);
  return result;
}

StatusOr<FrameResult> RobotPipeline::Process(const IngestFrame& frame, mapping::MultiClassMap& map,
                                             int commit_threads) {
  StatusOr<PreparedFrame> prepared = Prepare(frame);
  if (!prepared.ok()) return prepared.status();
  return CommitPreparedFrame(std::move(*prepared), frame, map, commit_threads, map_evidence_.get());
}

}  // namespace mapserver::pipeline
