// Recorded scan sequences replayed into an IngestSession (`mapctl replay`).
//
// Sources (recognised by their layout):
// - KITTI tracking sequence (`pcd/`, `calib/SSSS.txt`, `oxts*/`; readers/kitti_tracking.h):
//   base = the OXTS IMU, odom = the IMU frame of the first OXTS record (T_odom_base from the
//   devkit's OXTS poses; odometry is arbitrary), T_base_sensor = inverse of calib Tr_imu_to_velo,
//   every frame's OXTS fix as ScanFrame.gnss (horizontal_stddev_m = OXTS pos_accuracy), and with
//   poses provided T_map_sensor in the MAP's ENU frame (map_frame.h): the OXTS position and
//   Rz(yaw)·Ry(pitch)·Rx(roll) converted with LocalCartesian at the map's origin, times
//   T_imu_velo. The server's base_geodetic of such a frame is its OXTS fix.
// - KITTI raw drive as published (`velodyne_points/data/*.bin`, `oxts/`, the day's
//   `calib_imu_to_velo.txt` beside or above the drive folder; readers::OpenKittiRawDrive): as a
//   tracking sequence, with T_imu_velo from that file.
// - KITTI odometry sequence (`velodyne/*.bin`, optional `poses.txt` + `calib.txt`, optional
//   `times.txt`): base = sensor = the Velodyne; T_odom_base = T_velo0_velo from the camera poses.
//   No GNSS: provided poses stay in the sequence's own frame (the Velodyne at its first frame,
//   from the camera-0 poses), not ENU. Without times.txt a frame's time is 0.1 s times its number.
// - A ROS 1 bag (a file) or a ROS 2 bag in sqlite3 or MCAP storage (its folder with
//   metadata.yaml and .db3 / .mcap files, or one such file): PointCloud2 scans with odometry, /tf_static calibration,
//   NavSatFix and Imu (rosbag_replay_source.h).
// - A folder of `.pcd` / `.pcd.xz` files, in name order, time 0.1 s times the position when the
//   file has none. Without a poses file: no poses (identity odometry). With `poses.txt`: one line
//   per file (12 numbers, the row-major 3x4 pose of the sensor in its frame at the first scan, the
//   KITTI poses format), sent as odometry and as provided poses in that frame (not ENU). With
//   `poses.csv` (readers/enu_trajectory_csv.h: `t_s,x_m,y_m,z_m,qx,qy,qz,qw`, one row per file):
//   the times are the frames' (for files without one), and with its `# origin:` line the poses
//   are ENU at that origin, sent converted into the map's ENU frame (base = sensor), each pose's
//   geodetic point as FixOf for the map's origin (no ScanFrame.gnss: the CSV has no accuracy).
//
// Thread-safety: a source is read-only after Open; Read() may be called from one thread at a time.
#pragma once

#include <cstddef>
#include <functional>
#include <limits>
#include <memory>
#include <optional>
#include <string>

#include "client/ingest_session.h"
#include "client/map_frame.h"
#include "common/pose.h"
#include "common/scan.h"
#include "common/status.h"

namespace mapserver::client {

// Which poses a replay sends.
enum class ReplayPoses {
  kAuto,      // kProvided when the source has poses, else kOdometry
  kProvided,  // T_map_sensor = the source's ground-truth pose (INVALID_ARGUMENT if it has none)
  kOdometry,  // T_odom_base and T_base_sensor only; the server localizes
};

// One frame of a source, everything but the seq.
struct ReplayFrame {
  Scan scan;
  Transform3d T_odom_base = Transform3d::Identity();
  Transform3d T_base_sensor = Transform3d::Identity();
  std::optional<Transform3d> T_map_sensor;
  std::optional<GnssFix> gnss;  // sources with GNSS (OXTS)
};

// The frame of a source's provided poses (T_map_sensor).
enum class ReplayPoseFrame {
  kNone,         // no T_map_sensor (odometry only)
  kMapEnu,       // converted from GNSS/INS into the map's ENU frame (ReadInMap's `map_frame`)
  kSourceFrame,  // the source's own frame, not ENU (no GNSS): a map used only by such replays
};

class ReplaySource {
 public:
  virtual ~ReplaySource() = default;
  // Number of frames.
  virtual size_t size() const = 0;
  virtual ReplayPoseFrame pose_frame() const = 0;
  // The GNSS fix of frame `index` for sources with GNSS; nullopt for others (and out of range).
  virtual std::optional<Geodetic> FixOf(size_t index) const = 0;
  // Frame `index` (0-based position in the source) with T_map_sensor, for kMapEnu sources, in
  // `map_frame` (null: ENU at FixOf(0), for tools without a map); other sources ignore it.
  // Errors: OUT_OF_RANGE; the readers'; those of EnuMapFrame::T_map_base (FAILED_PRECONDITION
  // naming `map_origin` for a fix too far from the origin).
  virtual StatusOr<ReplayFrame> ReadInMap(size_t index, const EnuMapFrame* map_frame) const = 0;
  // ReadInMap(index, nullptr).
  StatusOr<ReplayFrame> Read(size_t index) const { return ReadInMap(index, nullptr); }
  // One line, e.g. "KITTI tracking sequence 0000 (100 scans), poses provided (OXTS, converted
  // into the map's ENU frame), GNSS fixes (OXTS)".
  virtual std::string Describe() const = 0;
};

// Inputs of a ROS 1 or ROS 2 bag (rosbag_replay_source.h); an empty topic is found by its type.
struct RosBagInputs {
  std::string cloud_topic;     // sensor_msgs/PointCloud2
  std::string odometry_topic;  // nav_msgs/Odometry; none in the bag: /tf into the base frame
  std::string fix_topic;       // sensor_msgs/NavSatFix
  std::string imu_topic;       // sensor_msgs/Imu (its orientation)
  std::string base_frame;      // empty: the odometry's child frame, else the cloud's frame
  double sync_tolerance_s = 0.05;  // most time between a cloud and the messages used with it
};

struct ReplaySourceOptions {
  ReplayPoses poses = ReplayPoses::kAuto;
  RosBagInputs bag;
};

// Opens `path` as one of the sources above (a ROS bag: rosbag_replay_source.h).
StatusOr<std::unique_ptr<ReplaySource>> OpenReplaySource(const std::string& path,
                                                         const ReplaySourceOptions& options);

// Opens `folder` as one of the sources above. Errors: NOT_FOUND for a missing folder or one
// that matches no layout (the message lists what was looked for); INVALID_ARGUMENT for
// kProvided on a source without poses; the readers' errors.
StatusOr<std::unique_ptr<ReplaySource>> OpenReplaySource(const std::string& folder,
                                                         ReplayPoses poses);

struct ReplayOptions {
  size_t first = 0;                                  // position of the first frame
  size_t count = std::numeric_limits<size_t>::max();  // at most this many frames
  // Real-time factor: 1 sends frames at their recorded rate, 2 twice as fast; 0 as fast as the
  // server acknowledges. Must be finite and >= 0.
  double rate = 0.0;
  // true: frame at position i has seq i + 1, so a replay that is run again continues after the
  // server's last durable seq (frames up to it are skipped). false: a new trajectory whose seqs
  // follow the robot's last durable seq.
  bool continue_sequence = false;
  // Called after each frame is handed to the session, and once at the end.
  std::function<void(const IngestProgress& progress, size_t frames_total)> on_progress;
};

// The frame a replay sends its poses in.
struct ReplayMapFrame {
  // kMapEnu sources: the map's ENU frame; nullopt for other sources or when every frame of the
  // selection is already durable (nothing to send).
  std::optional<EnuMapFrame> enu;
  // true: the map has no origin yet, so `enu` is at the fix of the first frame the replay sends,
  // which the server takes as the map's origin.
  bool origin_from_first_fix = false;
  // One line for people, e.g. "poses in the map's ENU frame at its origin (49.0110849,
  // 8.4230495, 112.94 m)" or "poses in the sequence's own frame ..., not ENU (no GNSS)".
  std::string description;
};

// The map frame a replay of `source` through `session` uses: for kMapEnu sources ENU at the map's
// origin (SessionAccepted.map_origin), or, when the map has none, at the fix of the first frame
// that the selection sends. Errors: INVALID_ARGUMENT for a bad selection; FAILED_PRECONDITION
// naming `map_origin` when that first fix lies farther than kMaxDistanceFromMapOriginM from the
// map's origin (a map created with the wrong origin: nothing is sent).
StatusOr<ReplayMapFrame> ChooseReplayMapFrame(const ReplaySource& source,
                                              const IngestSession& session,
                                              const ReplayOptions& options);

struct ReplayResult {
  size_t frames_total = 0;  // frames of the selection
  ReplayMapFrame map_frame;
  IngestProgress progress;
};

// Sends the selected frames of `source` through `session` (poses in ChooseReplayMapFrame's frame,
// GNSS fixes where the source has them), then Finish()es it.
// Errors: INVALID_ARGUMENT for a bad selection or rate; those of ChooseReplayMapFrame; the
// source's and the session's.
StatusOr<ReplayResult> Replay(const ReplaySource& source, IngestSession* session,
                              const ReplayOptions& options);

}  // namespace mapserver::client
