// An in-process fake of the map server's four gRPC services on 127.0.0.1 (a free port), for
// client tests over a real loopback channel. In-memory behaviour only:
// - IngestService: acks every frame durable once stored; a frame whose seq is already durable
//   for its robot is acked as duplicate and not stored again; SessionAccepted carries the
//   robot's last durable seq. Options slow the acks down, reject frames, or drop the stream
//   after K stored frames (optionally withholding the acks of the last few stored frames, the
//   "durable but not yet acknowledged" crash case), refuse new sessions for a while after the
//   drop (a server that is restarting), or stop listening altogether and come back on the same
//   port (Stop / Restart: the in-memory state, durable seqs included, survives).
// - MapService: answers configured responses and records the requests.
// - AdminService: maps and robots in memory (ALREADY_EXISTS / NOT_FOUND like the real one).
// - LocalizationService: the t_map_sensor of the latest stored frame of the robot.
// Thread-safety: options must be set before clients connect; the accessors lock.
#pragma once

#include <cstdint>
#include <functional>
#include <chrono>
#include <map>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <vector>

#include "mapserver/v1/admin.grpc.pb.h"
#include "mapserver/v1/ingest.grpc.pb.h"
#include "mapserver/v1/localization.grpc.pb.h"
#include "mapserver/v1/map.grpc.pb.h"
#include "common/status.h"

namespace mapserver::clienttest {

struct FakeServerOptions {
  // Sleep before each ack [ms] (flow-control tests).
  int ack_delay_ms = 0;
  // After this many stored frames (over all sessions), the stream is ended with `drop_code`,
  // once; 0 never.
  uint64_t drop_after_stored = 0;
  grpc::StatusCode drop_code = grpc::StatusCode::UNAVAILABLE;
  // With a drop: the acks of the last this many stored frames before the drop are never sent.
  uint64_t withhold_acks_before_drop = 0;
  // Frames with this seq are rejected (ack durable = false); 0 none.
  uint64_t reject_seq = 0;
  // For this long after the drop, new ingest sessions end at once with UNAVAILABLE [s]
  // (a server that is restarting); 0 none.
  double refuse_sessions_after_drop_s = 0.0;
  uint32_t max_points_per_frame = 200000;
  // SessionAccepted's other fields; map_origin unset: the map has none.
  std::optional<v1::GeodeticPoint> map_origin;
  uint64_t max_message_bytes = 0;
  double max_frames_per_s = 0.0;
  // When non-empty, every call must carry `authorization: Bearer <required_token>`.
  std::string required_token;
};

// What the fake saw of one ingest session.
struct FakeSessionStart {
  std::string robot_id;
  std::string map_id;
  bool resume = false;
};

class FakeMapServer {
 public:
  static StatusOr<std::unique_ptr<FakeMapServer>> Start(const FakeServerOptions& options = {});
  ~FakeMapServer();

  // Stops listening (open streams end as in a crash: the client sees UNAVAILABLE); the state
  // stays. Restart listens again on the same port with the same state.
  void Stop();
  Status Restart();

  // "127.0.0.1:<port>".
  std::string target() const;

  // ---- ingest observations ----
  // Every frame stored (each (robot, seq) once), in arrival order.
  std::vector<v1::ScanFrame> stored_frames() const;
  // How often each seq arrived (resends of durable frames included).
  std::map<uint64_t, int> received_counts() const;
  uint64_t duplicates_received() const;
  // Largest (frames received - acks sent) seen within one session.
  uint64_t max_in_flight() const;
  std::vector<FakeSessionStart> session_starts() const;
  // When each Ingest call arrived (refused ones included), and how many were refused.
  std::vector<std::chrono::steady_clock::time_point> ingest_call_times() const;
  int sessions_refused() const;
  // When the stream was dropped (drop_after_stored); nullopt before.
  std::optional<std::chrono::steady_clock::time_point> drop_time() const;
  // Sets the last durable seq of a robot (as if an earlier run stored frames up to it).
  void SetLastDurableSeq(const std::string& robot_id, uint64_t seq);

  // ---- map service ----
  void SetRegionResponse(const v1::GetRegionResponse& response);
  void SetCostmapResponse(const v1::GetCostmapResponse& response);
  void SetChanges(const std::vector<v1::BlockChange>& changes);
  void SetExport(const std::string& bytes, uint64_t map_version);
  v1::GetRegionRequest last_region_request() const;
  v1::GetCostmapRequest last_costmap_request() const;
  // The `authorization` metadata of the latest call of any service ("" when absent).
  std::string last_authorization() const;

  struct State;

 private:
  FakeMapServer() = default;
  // Builds and starts a gRPC server on port_ (0: a free one, stored in port_).
  Status Listen();
  std::shared_ptr<State> state_;
  struct Services;
  std::unique_ptr<Services> services_;
  std::unique_ptr<grpc::Server> server_;
  int port_ = 0;
};

}  // namespace mapserver::clienttest
