// The benchmarks' robots: the real kitti-tracking-0000 drive loaded once, and one robot that
// replays it into a map over a real gRPC IngestSession on the sensor's schedule, recording the
// send -> durable-ack latency of every frame. Shared by `mapbench fleet` and `mapbench scaleout`.
#pragma once

#include <chrono>
#include <cstdint>
#include <string>
#include <vector>

#include "client/map_client.h"
#include "client/replay_source.h"
#include "common/dynamic_probabilities.h"
#include "common/status.h"

namespace mapserver::bench {

using BenchClock = std::chrono::steady_clock;

// HDL-64 at 10 Hz.
inline constexpr double kSensorPeriodS = 0.1;
// What the robots' frames say produced their probabilities when they estimate on their side.
inline constexpr char kClientEstimateSource[] = "mapbench-client";

// The first `frames` frames of `data_dir`/kitti-tracking-0000 (fewer when the drive is shorter;
// robots loop over them) with the OXTS poses provided in ENU at the first frame's fix, which is
// `origin`: the maps' origin.
struct TrackingDrive {
  std::vector<client::ReplayFrame> frames;
  client::Geodetic origin;
};
StatusOr<TrackingDrive> LoadTrackingDrive(const std::string& data_dir, int frames);

// One robot's run.
struct RobotPlan {
  std::string target;    // the node's gRPC address
  std::string token;     // the robot's own token
  std::string robot_id;
  std::string map_id;
  int frames = 0;        // sent; frame i is drive frame i modulo the drive's length
  double period_s = kSensorPeriodS;
  BenchClock::time_point start;  // frame i is sent at start + i * period_s
};

struct RobotResult {
  Status status;
  std::vector<double> ack_latency_ms;
  uint64_t frames_acked = 0;
  uint64_t points_acked = 0;
  BenchClock::time_point last_send;
  // CPU time of the robot's own thread (encoding its in-memory frames and writing them to its
  // gRPC stream) [s].
  double thread_cpu_s = 0.0;
};

// Opens the robot's session and sends its frames on schedule (with `client_estimates`, when not
// empty, as the frames' probabilities), then waits for every ack. Runs on the calling thread.
RobotResult ReplayRobot(const RobotPlan& plan, const std::vector<client::ReplayFrame>& drive,
                        const std::vector<DynamicProbabilitiesPerPoint>& client_estimates = {});

}  // namespace mapserver::bench
