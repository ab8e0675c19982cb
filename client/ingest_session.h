// One robot's scan stream to the server (IngestService.Ingest), with flow control and resume.
//
// - Flow control: at most `max_in_flight` frames are sent and not yet acknowledged; Send()
//   blocks while the window is full, so a slow server slows the sender down.
// - Idempotency (DESIGN.md §8): (robot, seq) identifies a frame. Unacknowledged frames are kept;
//   when the stream breaks (UNAVAILABLE and the like) the session reconnects with
//   SessionStart.resume = true, drops the kept frames up to SessionAccepted.last_durable_seq and
//   resends only those after it, so the server never gets a durable frame twice.
// - Reconnecting outlasts a server restart: attempts back off exponentially (with jitter, capped)
//   and go on for `reconnect_total_s` (default 5 minutes) after the break; an error that would
//   come again on a new stream (UNAUTHENTICATED, PERMISSION_DENIED, NOT_FOUND, INVALID_ARGUMENT,
//   DATA_LOSS, FAILED_PRECONDITION, RESOURCE_EXHAUSTED, ...) ends the session at once. Open()
//   itself does not retry: a robot that starts while its server is down sees UNAVAILABLE.
// - Rejections: a rejecting Ack is recorded; with `stop_on_rejection` the next Send() or Finish()
//   returns FAILED_PRECONDITION naming the frame and the server's reason.
//
// Thread-safety: Send() and Finish() belong to one thread; progress(), rejections() and
// latest_pose() may be called from any thread. The MapClient must outlive the session.
#pragma once

#include <cstdint>
#include <functional>
#include <memory>
#include <optional>
#include <string>
#include <vector>

#include "client/map_client.h"
#include "common/dynamic_probabilities.h"
#include "common/point_codec.h"
#include "common/pose.h"
#include "common/scan.h"
#include "common/status.h"

namespace mapserver::client {

// A satellite fix of the robot body (ScanFrame.gnss).
struct GnssFix {
  Geodetic position;
  double horizontal_stddev_m = 1.0;  // must be > 0
};

// One ScanFrame before encoding.
struct IngestFrame {
  uint64_t seq = 0;  // >= 1, strictly increasing within and across sessions
  // points_sensor, ring (optional), timestamp_s, sensor_id.
  Scan scan;
  Transform3d T_odom_base = Transform3d::Identity();
  Transform3d T_base_sensor = Transform3d::Identity();
  std::optional<Transform3d> T_map_sensor;  // sent only when set (PoseSource PROVIDED)
  std::optional<GnssFix> gnss;
  // Estimated on the robot, one per point of `scan` (sent as 2 bytes per point,
  // common/packed_probabilities.h); empty: the server estimates. `probabilities_source` (1 to 64
  // printable characters) says what produced them.
  DynamicProbabilitiesPerPoint probabilities;
  std::string probabilities_source;
};

struct IngestOptions {
  std::string robot_id;
  std::string map_id;
  // SessionStart.resume of the first stream (reconnects inside the session always resume).
  bool resume = false;
  // Most frames sent and not yet acknowledged; >= 1.
  uint32_t max_in_flight = 8;
  // Reconnecting after the stream broke (see the top of the file): attempt k waits
  // min(reconnect_delay_s * 2^(k-1), reconnect_max_delay_s), scaled by a random factor in
  // [1 - reconnect_jitter, 1 + reconnect_jitter]; no attempt starts later than reconnect_total_s
  // after the break (the last one is moved up to it), then the session gives up with the last
  // attempt's error. reconnect_total_s = 0 disables reconnecting. Ranges: delays [0, 3600] s
  // (max >= first), jitter [0, 0.5], total [0, 1e6] s.
  double reconnect_total_s = 300.0;
  double reconnect_delay_s = 0.2;
  double reconnect_max_delay_s = 10.0;
  double reconnect_jitter = 0.1;
  // Optional cap on the attempts after one break (0 disables reconnecting, like
  // reconnect_total_s = 0); unset: only reconnect_total_s bounds them.
  std::optional<int> max_reconnects;
  // How ScanFrame.points is encoded (common/point_codec.h). The default, int16 delta-coded
  // records in a zstd frame (level 1), is lossy: x, y, z are rounded to a step of 4 mm (or
  // the coarser one a frame with points beyond +-131 m needs) and the intensity to 1/65535 of
  // the frame's largest. PointEncodingOfName("float32") sends the values exactly, as before.
  PointEncoding point_encoding;
  // A stream on which frames wait and no ack came for this long is treated as broken [s].
  double ack_timeout_s = 60.0;
  bool stop_on_rejection = true;
  // Called (from the session's reader thread) for every PoseEstimate; may be empty.
  std::function<void(const Pose&)> on_pose;
  // Estimation on the robot: called by Send, in seq order, for every frame to be sent that has
  // no probabilities yet, to fill `probabilities` and `probabilities_source` (e.g.
  // edge/robot_estimator.h, the server's estimators in the robot's process); the server then
  // skips its own estimator for the frame. An error fails that Send. Empty: the server estimates.
  std::function<Status(IngestFrame& frame)> estimate;
  // Called (from the reader thread, session lock held: keep it short) for every Ack of a
  // waiting frame: its seq and whether it is durable (false: rejected). May be empty.
  std::function<void(uint64_t seq, bool durable)> on_ack;
};

// Counters since Open.
struct IngestProgress {
  uint64_t frames_sent = 0;        // written to a stream (resends included)
  uint64_t frames_resent = 0;      // written again after a reconnect
  uint64_t frames_acked = 0;       // durable: acked, or covered by last_durable_seq on resume
  uint64_t frames_duplicate = 0;   // acked with Ack.duplicate
  uint64_t frames_rejected = 0;
  uint64_t frames_skipped = 0;     // not sent: seq <= last_durable_seq at Open
  uint64_t points_acked = 0;
  uint64_t reconnects = 0;
  uint64_t last_durable_seq = 0;   // highest seq known durable
  uint32_t max_in_flight_seen = 0;
};

struct FrameRejection {
  uint64_t seq = 0;
  std::string reason;  // Ack.rejection
};

class IngestSession {
 public:
  // Opens a stream, sends SessionStart and waits (timeout_s of the client) for SessionAccepted.
  // Errors: INVALID_ARGUMENT for bad options; the server's (NOT_FOUND, UNAUTHENTICATED, ...);
  // UNAVAILABLE / DEADLINE_EXCEEDED when it cannot be reached or does not answer.
  static StatusOr<std::unique_ptr<IngestSession>> Open(const MapClient& client,
                                                       const IngestOptions& options);

  IngestSession(const IngestSession&) = delete;
  IngestSession& operator=(const IngestSession&) = delete;
  // Cancels the stream if Finish() was not called (unacknowledged frames are then lost).
  ~IngestSession();

  // SessionAccepted of the first stream: frames up to this seq are already durable.
  uint64_t last_durable_seq_at_open() const;
  // The server's limits and the map's origin, from the latest SessionAccepted (a reconnect may
  // bring new ones, e.g. the origin a map without one took from a GNSS fix meanwhile).
  uint32_t max_points_per_frame() const;
  // The largest IngestRequest the server reads [bytes]; 0 when the server does not say (an older
  // server). Send() refuses larger frames before sending them.
  uint64_t max_message_bytes() const;
  // Frames per second the server reads from one stream; 0 when the server does not say.
  double max_frames_per_s() const;
  // The map's geodetic origin: the map frame is ENU there (common.proto, map_frame.h). nullopt
  // while the map has none (it then takes the first GNSS fix it receives).
  std::optional<Geodetic> map_origin() const;

  // Sends one frame, blocking while max_in_flight frames are unacknowledged, reconnecting when
  // the stream broke. A frame with seq <= last_durable_seq_at_open() is skipped (OK).
  // Errors: INVALID_ARGUMENT for a seq not above the previous one, too many points or a frame
  // larger than max_message_bytes(); FAILED_PRECONDITION after a rejection (stop_on_rejection);
  // the stream's error when it broke for good (e.g. UNAVAILABLE when no reconnect succeeded
  // within reconnect_total_s).
  Status Send(IngestFrame frame);

  // Waits until every sent frame is acknowledged (reconnecting as needed) at most `timeout_s`
  // (time spent reconnecting, itself bounded by reconnect_total_s, does not count), then closes
  // the stream. Errors: those of Send; DEADLINE_EXCEEDED naming the frames still unacknowledged.
  Status Finish(double timeout_s = 60.0);

  IngestProgress progress() const;
  std::vector<FrameRejection> rejections() const;
  std::optional<Pose> latest_pose() const;

 private:
  struct State;
  explicit IngestSession(std::unique_ptr<State> state);
  std::unique_ptr<State> state_;
};

}  // namespace mapserver::client
