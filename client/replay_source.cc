#include "client/replay_source.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <thread>
#include <utility>
#include <vector>

#include "readers/kitti_odometry.h"
#include "readers/kitti_oxts.h"
#include "readers/kitti_tracking.h"
#include "readers/kitti_velodyne.h"
#include "readers/pcd.h"

namespace mapserver {
namespace {

namespace fs = std::filesystem;

// Seconds between frames where a source has no time stamps (KITTI records at 10 Hz).
constexpr double kDefaultFramePeriodS = 0.1;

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

class TrackingSource : public ReplaySource {
 public:
  TrackingSource(readers::KittiTrackingSequence sequence, bool provided)
      : sequence_(std::move(sequence)), provided_(provided) {
    T_imu0_imu_ = readers::OxtsToPoses(sequence_.oxts).T_imu0_imu;
    T_imu_velo_ = sequence_.calib.T_velo_imu->inverse();
  }

  size_t size() const override { return sequence_.scan_frames.size(); }

  StatusOr<ReplayFrame> Read(size_t index) const override {
    if (index >= size()) return OutOfRange(index, size());
    const int frame = sequence_.scan_frames[index];
    const auto pose_index = static_cast<size_t>(frame);
    if (pose_index >= T_imu0_imu_.size()) {
      return NotFoundError(sequence_.ScanPath(frame) + ": no OXTS record for frame " +
                           std::to_string(frame));
    }
    StatusOr<Scan> scan = sequence_.ReadScan(frame);
    if (!scan.ok()) return scan.status();
    ReplayFrame out;
    out.scan = std::move(*scan);
    out.T_odom_base = T_imu0_imu_[pose_index];
    out.T_base_sensor = T_imu_velo_;
    if (provided_) out.T_map_sensor = sequence_.T_world_velo[pose_index];
    return out;
  }

  std::string Describe() const override {
    return "KITTI tracking sequence " + sequence_.sequence + " (" + std::to_string(size()) +
           " scans), " + (provided_ ? "poses provided (OXTS)" : "odometry only (OXTS)");
  }

 private:
  readers::KittiTrackingSequence sequence_;
  bool provided_;
  std::vector<Transform3d> T_imu0_imu_;
  Transform3d T_imu_velo_;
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

  StatusOr<ReplayFrame> Read(size_t index) const override {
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
           (provided_ ? "poses provided (poses.txt)"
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

class PcdFolderSource : public ReplaySource {
 public:
  explicit PcdFolderSource(std::vector<std::string> files) : files_(std::move(files)) {}

  size_t size() const override { return files_.size(); }

  StatusOr<ReplayFrame> Read(size_t index) const override {
    if (index >= size()) return OutOfRange(index, size());
    StatusOr<Scan> scan = readers::ReadPcd(files_[index]);
    if (!scan.ok()) return scan.status();
    ReplayFrame out;
    out.scan = std::move(*scan);
    if (out.scan.timestamp_s == 0.0) {
      out.scan.timestamp_s = kDefaultFramePeriodS * static_cast<double>(index);
    }
    return out;
  }

  std::string Describe() const override {
    return "PCD folder (" + std::to_string(size()) + " scans), no poses (identity odometry)";
  }

 private:
  std::vector<std::string> files_;
};

// The one calib/*.txt of a tracking folder names the sequence; "0000" when there are several.
std::string TrackingSequenceName(const std::string& folder) {
  const std::vector<std::string> calibs = ListFiles(folder + "/calib", {".txt"});
  if (calibs.size() != 1) return "0000";
  return fs::path(calibs.front()).stem().string();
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
  std::error_code ec;
  if (!fs::is_directory(folder, ec)) return NotFoundError(folder + ": not a folder");
  if (fs::is_directory(folder + "/pcd", ec) && HasOxtsFolder(folder)) {
    StatusOr<readers::KittiTrackingSequence> sequence =
        readers::OpenKittiTrackingSequence(folder, TrackingSequenceName(folder));
    if (!sequence.ok()) return sequence.status();
    return std::unique_ptr<ReplaySource>(
        std::make_unique<TrackingSource>(std::move(*sequence), poses != ReplayPoses::kOdometry));
  }
  if (fs::is_directory(folder + "/velodyne", ec)) return OpenVelodyneFolder(folder, poses);
  std::vector<std::string> pcds = ListFiles(folder, {".pcd", ".pcd.xz"});
  if (!pcds.empty()) {
    if (poses == ReplayPoses::kProvided) {
      return InvalidArgumentError("--poses provided: a PCD folder (" + folder +
                                  ") has no poses; use --poses odometry");
    }
    return std::unique_ptr<ReplaySource>(std::make_unique<PcdFolderSource>(std::move(pcds)));
  }
  return NotFoundError(folder +
                       ": not a replay source: expected a KITTI tracking folder (pcd/ and "
                       "oxts*/), a KITTI odometry folder (velodyne/*.bin) or .pcd[.xz] files");
}

StatusOr<ReplayResult> Replay(const ReplaySource& source, IngestSession* session,
                              const ReplayOptions& options) {
  if (!std::isfinite(options.rate) || options.rate < 0.0) {
    return InvalidArgumentError("rate: expected a finite number >= 0, got " +
                                std::to_string(options.rate));
  }
  if (options.first >= source.size()) {
    return InvalidArgumentError("first: " + std::to_string(options.first) +
                                " is beyond the source's " + std::to_string(source.size()) +
                                " frames");
  }
  ReplayResult result;
  result.frames_total = std::min(options.count, source.size() - options.first);
  const uint64_t seq_base = options.continue_sequence
                                ? uint64_t{1} + options.first
                                : session->last_durable_seq_at_open() + 1;
  using Clock = std::chrono::steady_clock;
  const Clock::time_point start = Clock::now();
  std::optional<double> first_timestamp_s;
  for (size_t k = 0; k < result.frames_total; ++k) {
    const uint64_t seq = seq_base + k;
    if (seq <= session->last_durable_seq_at_open()) {
      // Already durable on the server: Send skips it; do not even read it.
      IngestFrame skipped;
      skipped.seq = seq;
      MAPSERVER_RETURN_IF_ERROR(session->Send(std::move(skipped)));
      continue;
    }
    StatusOr<ReplayFrame> frame = source.Read(options.first + k);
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
    MAPSERVER_RETURN_IF_ERROR(session->Send(std::move(out)));
    if (options.on_progress) options.on_progress(session->progress(), result.frames_total);
  }
  MAPSERVER_RETURN_IF_ERROR(session->Finish());
  result.progress = session->progress();
  if (options.on_progress) options.on_progress(result.progress, result.frames_total);
  return result;
}

}  // namespace mapserver
