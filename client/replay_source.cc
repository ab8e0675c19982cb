#include "client/replay_source.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <thread>
#include <utility>
#include <vector>

#include "client/rosbag_replay_source.h"
#include "readers/enu_trajectory_csv.h"
#include "readers/kitti_odometry.h"
#include "readers/kitti_oxts.h"
#include "readers/kitti_tracking.h"
#include "readers/kitti_velodyne.h"
#include "readers/pcd.h"
#include "readers/rosbag/ros2_bag.h"

namespace mapserver::client {
namespace {

namespace fs = std::filesystem;

// Seconds between frames where a source has no time stamps (KITTI records at 10 Hz).
constexpr double kDefaultFramePeriodS = 0.1;

// What a KITTI odometry replay's provided poses are: no GNSS, so not the map's ENU frame.
constexpr const char* kOdometryFrameNote =
    "poses in the sequence's own frame (the Velodyne at its first frame, from the camera-0 "
    "poses.txt), not ENU (no GNSS)";

Status OutOfRange(size_t index, size_t size) {
  return OutOfRangeError("frame " + std::to_string(index) + ": the source has " +
                         std::to_string(size) + " frames");
}

// Sorted regular files of `dir` whose names end with one of `suffixes`.
std::vector<std::string> ListFiles(const std::string& dir,
                                   const std::vector<std::string>& suffixes) {
  std::vector<std::string> files;
  std::error_code ec;
  for (fs::directory_iterator it(dir, ec), end; !ec && it != end; it.increment(ec)) {
    if (!it->is_regular_file(ec)) continue;
    const std::string name = it->path().filename().string();
    for (const std::string& suffix : suffixes) {
      if (name.size() > suffix.size() && name.ends_with(suffix)) {
        files.push_back(it->path().string());
        break;
      }
    }
  }
  std::sort(files.begin(), files.end());
  return files;
}

// The GNSS/INS pose of one OXTS record: OXTS angles are those of the IMU in the local ENU frame
// (yaw 0 = east, counter-clockwise), as InsPose expects.
InsPose InsPoseOf(const readers::OxtsRecord& r) {
  return {{r.lat_deg, r.lon_deg, r.alt_m}, r.roll_rad, r.pitch_rad, r.yaw_rad};
}

class TrackingSource : public ReplaySource {
 public:
  // Errors: those of EnuMapFrame::AtOrigin for a bad first fix.
  static StatusOr<std::unique_ptr<ReplaySource>> Create(readers::KittiTrackingSequence sequence,
                                                        bool provided) {
    std::unique_ptr<TrackingSource> source(new TrackingSource(std::move(sequence), provided));
    if (source->size() > 0) {
      const std::optional<Geodetic> first_fix = source->FixOf(0);
      if (!first_fix) return source->MissingOxts(0);
      StatusOr<EnuMapFrame> frame = EnuMapFrame::AtOrigin(*first_fix, "oxts.position");
      if (!frame.ok()) return frame.status();
      source->default_map_frame_ = std::move(*frame);
    }
    return std::unique_ptr<ReplaySource>(std::move(source));
  }

  size_t size() const override { return sequence_.scan_frames.size(); }

  ReplayPoseFrame pose_frame() const override {
    return provided_ ? ReplayPoseFrame::kMapEnu : ReplayPoseFrame::kNone;
  }

  std::optional<Geodetic> FixOf(size_t index) const override {
    const readers::OxtsRecord* record = OxtsOf(index);
    if (record == nullptr) return std::nullopt;
    return Geodetic{record->lat_deg, record->lon_deg, record->alt_m};
  }

  StatusOr<ReplayFrame> ReadInMap(size_t index, const EnuMapFrame* map_frame) const override {
    if (index >= size()) return OutOfRange(index, size());
    const readers::OxtsRecord* oxts = OxtsOf(index);
    if (oxts == nullptr) return MissingOxts(index);
    const int frame = sequence_.scan_frames[index];
    const std::string field = "frame " + std::to_string(frame) + " oxts";
    if (!std::isfinite(oxts->pos_accuracy_m) || oxts->pos_accuracy_m <= 0.0) {
      // The fix goes out as ScanFrame.gnss, whose horizontal_stddev_m must be > 0; an unknown
      // accuracy is not replaced by a guess.
      return InvalidArgumentError(field + ".pos_accuracy: expected a finite number > 0 (sent as "
                                  "gnss.horizontal_stddev_m), got " +
                                  std::to_string(oxts->pos_accuracy_m));
    }
    ReplayFrame out;
    if (provided_) {
      const EnuMapFrame* map = map_frame != nullptr ? map_frame : &*default_map_frame_;
      StatusOr<Transform3d> T_map_imu = map->T_map_base(InsPoseOf(*oxts), field);
      if (!T_map_imu.ok()) return T_map_imu.status();
      // The same T_imu_velo as T_base_sensor, so that the server's T_map_base
      // (T_map_sensor · inv(T_base_sensor)) is T_map_imu and its base_geodetic the fix.
      out.T_map_sensor = *T_map_imu * T_imu_velo_;
    }
    StatusOr<Scan> scan = sequence_.ReadScan(frame);
    if (!scan.ok()) return scan.status();
    out.scan = std::move(*scan);
    out.T_odom_base = T_imu0_imu_[static_cast<size_t>(frame)];
    out.T_base_sensor = T_imu_velo_;
    out.gnss = GnssFix{{oxts->lat_deg, oxts->lon_deg, oxts->alt_m}, oxts->pos_accuracy_m};
    return out;
  }

  std::string Describe() const override {
    return std::string(sequence_.raw_layout ? "KITTI raw drive " : "KITTI tracking sequence ") + sequence_.sequence +
           " (" + std::to_string(size()) + " scans), " +
           (provided_ ? "poses provided (OXTS, converted into the map's ENU frame)"
                      : "odometry only (OXTS)") +
           ", GNSS fixes (OXTS)";
  }

 private:
  TrackingSource(readers::KittiTrackingSequence sequence, bool provided)
      : sequence_(std::move(sequence)), provided_(provided) {
    T_imu0_imu_ = readers::OxtsToPoses(sequence_.oxts).T_imu0_imu;
    T_imu_velo_ = sequence_.calib.T_velo_imu->inverse();
  }

  // The OXTS record of position `index`, or null (out of range, or the drive has no record for
  // the scan's frame).
  const readers::OxtsRecord* OxtsOf(size_t index) const {
    if (index >= size()) return nullptr;
    const auto pose_index = static_cast<size_t>(sequence_.scan_frames[index]);
    if (pose_index >= sequence_.oxts.size() || pose_index >= T_imu0_imu_.size()) return nullptr;
    return &sequence_.oxts[pose_index];
  }

  Status MissingOxts(size_t index) const {
    const int frame = sequence_.scan_frames[index];
    return NotFoundError(sequence_.ScanPath(frame) + ": no OXTS record for frame " +
                         std::to_string(frame));
  }

  readers::KittiTrackingSequence sequence_;
  bool provided_;
  std::vector<Transform3d> T_imu0_imu_;
  Transform3d T_imu_velo_;
  // ENU at the fix of position 0: Read()'s frame when no map frame is given.
  std::optional<EnuMapFrame> default_map_frame_;
};

class VelodyneSource : public ReplaySource {
 public:
  VelodyneSource(std::vector<std::string> files, std::vector<int> frames,
                 std::vector<Transform3d> T_velo0_velo, std::vector<double> times_s, bool provided)
      : files_(std::move(files)),
        frames_(std::move(frames)),
        T_velo0_velo_(std::move(T_velo0_velo)),
        times_s_(std::move(times_s)),
        provided_(provided) {}

  size_t size() const override { return files_.size(); }

  ReplayPoseFrame pose_frame() const override {
    return provided_ ? ReplayPoseFrame::kSourceFrame : ReplayPoseFrame::kNone;
  }

  std::optional<Geodetic> FixOf(size_t /*index*/) const override { return std::nullopt; }

  StatusOr<ReplayFrame> ReadInMap(size_t index, const EnuMapFrame* /*map_frame*/) const override {
    if (index >= size()) return OutOfRange(index, size());
    const auto frame = static_cast<size_t>(frames_[index]);
    StatusOr<Scan> scan = readers::ReadKittiVelodyneBin(files_[index]);
    if (!scan.ok()) return scan.status();
    ReplayFrame out;
    out.scan = std::move(*scan);
    out.scan.timestamp_s = frame < times_s_.size() ? times_s_[frame]
                                                   : kDefaultFramePeriodS * static_cast<double>(frame);
    if (!T_velo0_velo_.empty()) {
      if (frame >= T_velo0_velo_.size()) {
        return NotFoundError(files_[index] + ": poses.txt has no line for frame " +
                             std::to_string(frame));
      }
      out.T_odom_base = T_velo0_velo_[frame];
      if (provided_) out.T_map_sensor = T_velo0_velo_[frame];
    }
    return out;
  }

  std::string Describe() const override {
    return "KITTI odometry sequence (" + std::to_string(size()) + " velodyne scans), " +
           (provided_ ? "poses provided (poses.txt): " + std::string(kOdometryFrameNote)
                      : (T_velo0_velo_.empty() ? "no poses (identity odometry)"
                                               : "odometry only (poses.txt)"));
  }

 private:
  std::vector<std::string> files_;
  std::vector<int> frames_;  // frame number of each file (its name)
  std::vector<Transform3d> T_velo0_velo_;
  std::vector<double> times_s_;
  bool provided_;
};

// The poses of a PCD folder: poses.txt (KITTI format, the sensor at its first scan) or poses.csv
// (readers::ReadPoseCsv: with times, and with an origin line in ENU).
struct PcdFolderPoses {
  std::vector<Transform3d> T_frame_sensor;  // empty: none; else one per file
  std::vector<double> times_s;              // poses.csv: one per file
  std::optional<EnuMapFrame> csv_enu;       // poses.csv with an origin: ENU at it
  std::string file;                         // "poses.txt" / "poses.csv"
};

class PcdFolderSource : public ReplaySource {
 public:
  PcdFolderSource(std::vector<std::string> files, PcdFolderPoses poses, bool provided)
      : files_(std::move(files)), poses_(std::move(poses)), provided_(provided) {}

  size_t size() const override { return files_.size(); }

  ReplayPoseFrame pose_frame() const override {
    if (!provided_) return ReplayPoseFrame::kNone;
    return poses_.csv_enu ? ReplayPoseFrame::kMapEnu : ReplayPoseFrame::kSourceFrame;
  }

  std::optional<Geodetic> FixOf(size_t index) const override {
    if (!poses_.csv_enu || index >= size()) return std::nullopt;
    return poses_.csv_enu->ToGeodetic(poses_.T_frame_sensor[index].translation());
  }

  StatusOr<ReplayFrame> ReadInMap(size_t index, const EnuMapFrame* map_frame) const override {
    if (index >= size()) return OutOfRange(index, size());
    StatusOr<Scan> scan = readers::ReadPcd(files_[index]);
    if (!scan.ok()) return scan.status();
    ReplayFrame out;
    out.scan = std::move(*scan);
    if (out.scan.timestamp_s == 0.0) {
      out.scan.timestamp_s =
          poses_.times_s.empty() ? kDefaultFramePeriodS * static_cast<double>(index) : poses_.times_s[index];
    }
    if (poses_.T_frame_sensor.empty()) return out;
    const Transform3d& T = poses_.T_frame_sensor[index];
    out.T_odom_base = T;
    if (!provided_) return out;
    if (!poses_.csv_enu) {
      out.T_map_sensor = T;
      return out;
    }
    // ENU at the CSV's origin -> the local ENU at the pose -> the map's frame.
    const Geodetic at = *FixOf(index);
    const Eigen::Matrix3d R_enu_local_sensor = poses_.csv_enu->R_map_enu_local(at).transpose() * T.linear();
    const EnuMapFrame& map = map_frame != nullptr ? *map_frame : *poses_.csv_enu;
    StatusOr<Transform3d> T_map_sensor =
        map.T_map_base(at, R_enu_local_sensor, files_[index] + " (" + poses_.file + ")");
    if (!T_map_sensor.ok()) return T_map_sensor.status();
    out.T_map_sensor = *T_map_sensor;
    return out;
  }

  std::string Describe() const override {
    std::string poses = "no poses (identity odometry)";
    if (!poses_.T_frame_sensor.empty() && !provided_) poses = "odometry only (" + poses_.file + ")";
    if (!poses_.T_frame_sensor.empty() && provided_) {
      poses = poses_.csv_enu ? "poses provided (" + poses_.file +
                                   ", ENU at its origin, converted into the map's ENU frame)"
                             : "poses provided (" + poses_.file + ", in its own frame; not ENU)";
    }
    return "PCD folder (" + std::to_string(size()) + " scans), " + poses;
  }

 private:
  std::vector<std::string> files_;
  PcdFolderPoses poses_;
  bool provided_;
};

// poses.txt or poses.csv of a PCD folder with `files` scans; none when it has neither.
StatusOr<PcdFolderPoses> ReadPcdFolderPoses(const std::string& folder, size_t files) {
  std::error_code ec;
  const bool txt = fs::exists(folder + "/poses.txt", ec), csv = fs::exists(folder + "/poses.csv", ec);
  if (txt && csv) {
    return InvalidArgumentError(folder + ": both poses.txt and poses.csv; keep the one to replay");
  }
  PcdFolderPoses poses;
  if (txt) {
    poses.file = "poses.txt";
    StatusOr<std::vector<Transform3d>> read = readers::ReadKittiOdometryPoses(folder + "/poses.txt");
    if (!read.ok()) return read.status();
    poses.T_frame_sensor = std::move(*read);
  } else if (csv) {
    poses.file = "poses.csv";
    StatusOr<readers::PoseCsv> read = readers::ReadPoseCsv(folder + "/poses.csv");
    if (!read.ok()) return read.status();
    for (const readers::PoseCsvRow& row : read->rows) {
      Transform3d T = Transform3d::Identity();
      T.linear() = row.rotation.toRotationMatrix();
      T.translation() = row.position_m;
      poses.T_frame_sensor.push_back(T);
      poses.times_s.push_back(row.t_s);
    }
    if (read->origin) {
      StatusOr<EnuMapFrame> enu = EnuMapFrame::AtOrigin(
          Geodetic{read->origin->lat_deg, read->origin->lon_deg, read->origin->alt_m}, "poses.csv origin");
      if (!enu.ok()) return enu.status();
      poses.csv_enu = std::move(*enu);
    }
  }
  if ((txt || csv) && poses.T_frame_sensor.size() != files) {
    return InvalidArgumentError(folder + "/" + poses.file + ": " + std::to_string(poses.T_frame_sensor.size()) +
                                " poses for " + std::to_string(files) + " PCD files (one per file, in name order)");
  }
  return poses;
}

bool HasOxtsFolder(const std::string& folder) {
  std::error_code ec;
  for (fs::directory_iterator it(folder, ec), end; !ec && it != end; it.increment(ec)) {
    if (it->is_directory(ec) && it->path().filename().string().starts_with("oxts")) return true;
  }
  return false;
}

StatusOr<std::vector<double>> ReadTimes(const std::string& path) {
  std::ifstream in(path);
  if (!in) return NotFoundError(path + ": cannot open");
  std::vector<double> times_s;
  double t = 0.0;
  while (in >> t) times_s.push_back(t);
  if (!in.eof()) {
    return InvalidArgumentError(path + ": expected one number per line, stopped after " +
                                std::to_string(times_s.size()) + " values");
  }
  return times_s;
}

StatusOr<std::unique_ptr<ReplaySource>> OpenVelodyneFolder(const std::string& folder,
                                                           ReplayPoses poses) {
  std::vector<std::string> files = ListFiles(folder + "/velodyne", {".bin"});
  if (files.empty()) return NotFoundError(folder + "/velodyne: no .bin scans");
  std::vector<int> frames;
  for (const std::string& file : files) {
    const std::string stem = fs::path(file).stem().string();
    char* end = nullptr;
    const long frame = std::strtol(stem.c_str(), &end, 10);
    if (stem.empty() || *end != '\0' || frame < 0 || frame > 100000000) {
      return InvalidArgumentError(file + ": expected a frame number as the file name");
    }
    frames.push_back(static_cast<int>(frame));
  }
  const bool has_poses = fs::exists(folder + "/poses.txt");
  if (poses == ReplayPoses::kProvided && !has_poses) {
    return InvalidArgumentError("--poses provided: " + folder + " has no poses.txt");
  }
  std::vector<Transform3d> T_velo0_velo;
  if (has_poses) {
    StatusOr<std::vector<Transform3d>> camera = readers::ReadKittiOdometryPoses(folder + "/poses.txt");
    if (!camera.ok()) return camera.status();
    StatusOr<readers::KittiOdometryCalib> calib =
        readers::ReadKittiOdometryCalib(folder + "/calib.txt");
    if (!calib.ok()) return calib.status();
    T_velo0_velo = readers::LidarPosesFromCameraPoses(*camera, calib->T_cam0_velo);
  }
  std::vector<double> times_s;
  if (fs::exists(folder + "/times.txt")) {
    StatusOr<std::vector<double>> times = ReadTimes(folder + "/times.txt");
    if (!times.ok()) return times.status();
    times_s = std::move(*times);
  }
  const bool provided = has_poses && poses != ReplayPoses::kOdometry;
  return std::unique_ptr<ReplaySource>(std::make_unique<VelodyneSource>(
      std::move(files), std::move(frames), std::move(T_velo0_velo), std::move(times_s), provided));
}

}  // namespace

StatusOr<std::unique_ptr<ReplaySource>> OpenReplaySource(const std::string& folder,
                                                         ReplayPoses poses) {
  ReplaySourceOptions options;
  options.poses = poses;
  return OpenReplaySource(folder, options);
}

StatusOr<std::unique_ptr<ReplaySource>> OpenReplaySource(const std::string& path,
                                                         const ReplaySourceOptions& options) {
  const std::string& folder = path;
  const ReplayPoses poses = options.poses;
  std::error_code ec;
  if (fs::is_regular_file(path, ec)) {
    if (LooksLikeRosBag(path) || readers::LooksLikeRos2Bag(path)) return OpenRosBagSource(path, options);
    return NotFoundError(path + ": a file that is not a ROS 1 bag (#ROSBAG V2.0) or a ROS 2 bag's .db3 or .mcap; the other "
                         "sources are folders");
  }
  if (!fs::is_directory(folder, ec)) return NotFoundError(folder + ": not a folder or a ROS bag");
  if (readers::LooksLikeRos2Bag(folder)) return OpenRosBagSource(folder, options);
  const bool raw_drive = fs::is_directory(folder + "/velodyne_points/data", ec) && fs::is_directory(folder + "/oxts", ec);
  if (raw_drive || (fs::is_directory(folder + "/pcd", ec) && HasOxtsFolder(folder))) {
    StatusOr<readers::KittiTrackingSequence> sequence = readers::OpenKittiDrive(folder);
    if (!sequence.ok()) return sequence.status();
    return TrackingSource::Create(std::move(*sequence), poses != ReplayPoses::kOdometry);
  }
  if (fs::is_directory(folder + "/velodyne", ec)) return OpenVelodyneFolder(folder, poses);
  std::vector<std::string> pcds = ListFiles(folder, {".pcd", ".pcd.xz"});
  if (!pcds.empty()) {
    StatusOr<PcdFolderPoses> read = ReadPcdFolderPoses(folder, pcds.size());
    if (!read.ok()) return read.status();
    if (read->T_frame_sensor.empty() && poses == ReplayPoses::kProvided) {
      return InvalidArgumentError("--poses provided: a PCD folder (" + folder +
                                  ") without poses.txt or poses.csv has no poses; use --poses odometry");
    }
    const bool provided = !read->T_frame_sensor.empty() && poses != ReplayPoses::kOdometry;
    return std::unique_ptr<ReplaySource>(std::make_unique<PcdFolderSource>(std::move(pcds), std::move(*read), provided));
  }
  return NotFoundError(folder +
                       ": not a replay source: expected a KITTI tracking folder (pcd/ and "
                       "oxts*/), a KITTI raw drive (velodyne_points/data/*.bin and oxts/), a KITTI "
                       "odometry folder (velodyne/*.bin) or .pcd[.xz] files (or a ROS 1 bag file, or a ROS 2 bag folder)");
}

namespace {

Status CheckSelection(const ReplaySource& source, const ReplayOptions& options) {
  if (!std::isfinite(options.rate) || options.rate < 0.0) {
    return InvalidArgumentError("rate: expected a finite number >= 0, got " +
                                std::to_string(options.rate));
  }
  if (options.first >= source.size()) {
    return InvalidArgumentError("first: " + std::to_string(options.first) +
                                " is beyond the source's " + std::to_string(source.size()) +
                                " frames");
  }
  return Status::Ok();
}

// Frames of the selection and the seq of its first one.
struct Selection {
  size_t frames = 0;
  uint64_t seq_base = 0;
};

Selection SelectionOf(const ReplaySource& source, const IngestSession& session,
                      const ReplayOptions& options) {
  Selection selection;
  selection.frames = std::min(options.count, source.size() - options.first);
  selection.seq_base = options.continue_sequence ? uint64_t{1} + options.first
                                                 : session.last_durable_seq_at_open() + 1;
  return selection;
}

// Position in the source of the first frame the replay sends (frames whose seq is already
// durable are skipped), or nullopt when it sends none.
std::optional<size_t> FirstSentPosition(const Selection& selection, const IngestSession& session,
                                        const ReplayOptions& options) {
  const uint64_t durable = session.last_durable_seq_at_open();
  const uint64_t skipped = durable >= selection.seq_base ? durable - selection.seq_base + 1 : 0;
  if (skipped >= selection.frames) return std::nullopt;
  return options.first + static_cast<size_t>(skipped);
}

std::string DescribeOrigin(const Geodetic& g) {
  char text[96];
  std::snprintf(text, sizeof(text), "(%.7f, %.7f, %.2f m)", g.lat_deg, g.lon_deg, g.alt_m);
  return text;
}

}  // namespace

StatusOr<ReplayMapFrame> ChooseReplayMapFrame(const ReplaySource& source,
                                              const IngestSession& session,
                                              const ReplayOptions& options) {
  MAPSERVER_RETURN_IF_ERROR(CheckSelection(source, options));
  ReplayMapFrame out;
  switch (source.pose_frame()) {
    case ReplayPoseFrame::kNone:
      out.description = "no poses sent: the server localizes or chains odometry";
      return out;
    case ReplayPoseFrame::kSourceFrame:
      out.description = kOdometryFrameNote;
      return out;
    case ReplayPoseFrame::kMapEnu:
      break;
  }
  const std::optional<size_t> first_sent =
      FirstSentPosition(SelectionOf(source, session, options), session, options);
  if (!first_sent) {
    out.description = "nothing to send: every frame of the selection is durable already";
    return out;
  }
  const std::optional<Geodetic> first_fix = source.FixOf(*first_sent);
  if (!first_fix) {
    return NotFoundError("frame " + std::to_string(*first_sent) + ": the source has no GNSS fix");
  }
  const std::optional<Geodetic> map_origin = session.map_origin();
  StatusOr<EnuMapFrame> enu = SessionMapFrame(session, *first_fix);
  if (!enu.ok()) return enu.status();
  // A map whose origin is far from the data would get every pose hundreds of km away: say so
  // before anything is sent.
  if (StatusOr<Eigen::Vector3d> p_map = enu->ToMap(*first_fix, "the first frame's GNSS fix");
      !p_map.ok()) {
    return p_map.status();
  }
  out.origin_from_first_fix = !map_origin.has_value();
  out.description =
      map_origin ? "poses in the map's ENU frame at its origin " + DescribeOrigin(*map_origin)
                 : "the map has no origin yet: poses in the ENU frame at the first sent frame's "
                   "GNSS fix " +
                       DescribeOrigin(*first_fix) +
                       ", which the server takes as the map's origin";
  out.enu = std::move(*enu);
  return out;
}

StatusOr<ReplayResult> Replay(const ReplaySource& source, IngestSession* session,
                              const ReplayOptions& options) {
  StatusOr<ReplayMapFrame> map_frame = ChooseReplayMapFrame(source, *session, options);
  if (!map_frame.ok()) return map_frame.status();
  ReplayResult result;
  result.map_frame = std::move(*map_frame);
  const Selection selection = SelectionOf(source, *session, options);
  result.frames_total = selection.frames;
  const EnuMapFrame* enu = result.map_frame.enu ? &*result.map_frame.enu : nullptr;
  using Clock = std::chrono::steady_clock;
  const Clock::time_point start = Clock::now();
  std::optional<double> first_timestamp_s;
  for (size_t k = 0; k < result.frames_total; ++k) {
    const uint64_t seq = selection.seq_base + k;
    if (seq <= session->last_durable_seq_at_open()) {
      // Already durable on the server: Send skips it; do not even read it.
      IngestFrame skipped;
      skipped.seq = seq;
      MAPSERVER_RETURN_IF_ERROR(session->Send(std::move(skipped)));
      continue;
    }
    StatusOr<ReplayFrame> frame = source.ReadInMap(options.first + k, enu);
    if (!frame.ok()) return frame.status();
    if (options.rate > 0.0) {
      if (!first_timestamp_s) first_timestamp_s = frame->scan.timestamp_s;
      const double due_s = (frame->scan.timestamp_s - *first_timestamp_s) / options.rate;
      if (std::isfinite(due_s) && due_s > 0.0) {
        std::this_thread::sleep_until(
            start + std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(due_s)));
      }
    }
    IngestFrame out;
    out.seq = seq;
    out.scan = std::move(frame->scan);
    out.T_odom_base = frame->T_odom_base;
    out.T_base_sensor = frame->T_base_sensor;
    out.T_map_sensor = frame->T_map_sensor;
    out.gnss = frame->gnss;
    MAPSERVER_RETURN_IF_ERROR(session->Send(std::move(out)));
    if (options.on_progress) options.on_progress(session->progress(), result.frames_total);
  }
  MAPSERVER_RETURN_IF_ERROR(session->Finish());
  result.progress = session->progress();
  if (options.on_progress) options.on_progress(result.progress, result.frames_total);
  return result;
}

}  // namespace mapserver::client
