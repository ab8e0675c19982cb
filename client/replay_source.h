// Recorded scan sequences replayed into an IngestSession (`mapctl replay`).
//
// Sources (recognised by their layout):
// - KITTI tracking sequence (`pcd/`, `calib/SSSS.txt`, `oxts*/`; readers/kitti_tracking.h):
//   base = the OXTS IMU, odom = the IMU frame of the first OXTS record. T_odom_base from OXTS,
//   T_base_sensor = inverse of calib Tr_imu_to_velo, and with poses provided T_map_sensor =
//   T_world_velo of the reader (map = odom for a replay).
// - KITTI odometry sequence (`velodyne/*.bin`, optional `poses.txt` + `calib.txt`, optional
//   `times.txt`): base = sensor = the Velodyne; T_odom_base = T_velo0_velo from the camera poses.
//   Without times.txt a frame's time is 0.1 s times its number.
// - A folder of `.pcd` / `.pcd.xz` files, in name order: no poses (identity odometry), time
//   0.1 s times the position when the file has none.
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
#include "server/core/pose.h"
#include "server/core/scan.h"
#include "server/core/status.h"

namespace mapserver {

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
};

class ReplaySource {
 public:
  virtual ~ReplaySource() = default;
  // Number of frames.
  virtual size_t size() const = 0;
  // Frame `index` (0-based position in the source). Errors: OUT_OF_RANGE; the readers'.
  virtual StatusOr<ReplayFrame> Read(size_t index) const = 0;
  // One line, e.g. "KITTI tracking sequence 0000 (101 scans), poses provided (OXTS)".
  virtual std::string Describe() const = 0;
};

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

struct ReplayResult {
  size_t frames_total = 0;  // frames of the selection
  IngestProgress progress;
};

// Sends the selected frames of `source` through `session`, then Finish()es it.
// Errors: INVALID_ARGUMENT for a bad selection or rate; the source's and the session's.
StatusOr<ReplayResult> Replay(const ReplaySource& source, IngestSession* session,
                              const ReplayOptions& options);

}  // namespace mapserver
