#include "tests/bench/robot_replay.h"

#include <mutex>
#include <thread>
#include <utility>

#include "client/ingest_session.h"
#include "tests/bench/cpu_time.h"

namespace mapserver::bench {

using namespace ::mapserver::client;  // the client library the robots use

StatusOr<TrackingDrive> LoadTrackingDrive(const std::string& data_dir, int frames) {
  const std::string folder = data_dir + "/kitti-tracking-0000";
  auto source = OpenReplaySource(folder, ReplayPoses::kProvided);
  if (!source.ok()) return source.status();
  // Read() converts the OXTS poses into ENU at the first frame's fix: the map's origin.
  const std::optional<Geodetic> first_fix = (*source)->FixOf(0);
  if (!first_fix) return FailedPreconditionError(folder + " has no GNSS fix for its first frame");
  TrackingDrive drive;
  drive.origin = *first_fix;
  const size_t n = std::min<size_t>((*source)->size(), static_cast<size_t>(std::max(frames, 1)));
  for (size_t i = 0; i < n; ++i) {
    auto frame = (*source)->Read(i);
    if (!frame.ok()) return frame.status();
    drive.frames.push_back(std::move(*frame));
  }
  return drive;
}

RobotResult ReplayRobot(const RobotPlan& plan, const std::vector<ReplayFrame>& drive,
                        const std::vector<DynamicProbabilitiesPerPoint>& client_estimates) {
  RobotResult result;
  const double cpu_start_s = ThreadCpuSeconds();
  struct CountCpu {
    RobotResult& result;
    double start_s;
    ~CountCpu() { result.thread_cpu_s = ThreadCpuSeconds() - start_s; }
  } count_cpu{result, cpu_start_s};
  ClientOptions client_options;
  client_options.token = plan.token;
  auto client = MapClient::Connect(plan.target, client_options);
  if (!client.ok()) {
    result.status = client.status();
    return result;
  }
  std::mutex mutex;
  std::vector<BenchClock::time_point> sent(static_cast<size_t>(plan.frames) + 1);
  IngestOptions options;
  options.robot_id = plan.robot_id;
  options.map_id = plan.map_id;
  options.max_in_flight = 8;
  options.on_ack = [&](uint64_t seq, bool durable) {
    if (!durable || seq == 0 || seq > static_cast<uint64_t>(plan.frames)) return;
    std::lock_guard lock(mutex);
    result.ack_latency_ms.push_back(1000.0 * std::chrono::duration<double>(BenchClock::now() - sent[seq]).count());
  };
  auto session = IngestSession::Open(*client, options);
  if (!session.ok()) {
    result.status = session.status();
    return result;
  }
  for (int i = 0; i < plan.frames; ++i) {
    std::this_thread::sleep_until(plan.start + std::chrono::duration_cast<BenchClock::duration>(
                                                   std::chrono::duration<double>(plan.period_s * i)));
    const ReplayFrame& f = drive[static_cast<size_t>(i) % drive.size()];
    IngestFrame frame;
    frame.seq = static_cast<uint64_t>(i) + 1;
    frame.scan = f.scan;
    frame.scan.timestamp_s = plan.period_s * i;
    frame.T_odom_base = f.T_odom_base;
    frame.T_base_sensor = f.T_base_sensor;
    frame.T_map_sensor = f.T_map_sensor;
    if (!client_estimates.empty()) {
      frame.probabilities = client_estimates[static_cast<size_t>(i) % client_estimates.size()];
      frame.probabilities_source = kClientEstimateSource;
    }
    {
      std::lock_guard lock(mutex);
      sent[frame.seq] = BenchClock::now();
    }
    if (Status s = (*session)->Send(std::move(frame)); !s.ok()) {
      result.status = s;
      return result;
    }
  }
  result.last_send = BenchClock::now();
  result.status = (*session)->Finish(120.0);
  const IngestProgress progress = (*session)->progress();
  result.frames_acked = progress.frames_acked;
  result.points_acked = progress.points_acked;
  return result;
}

}  // namespace mapserver::bench
