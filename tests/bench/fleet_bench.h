// `mapbench fleet`: N robots (1, 2, 4 by default) replay the real kitti-tracking-0000 frames
// concurrently into one map of a mapserver started in this process, over real loopback gRPC with
// their own tokens, each at the sensor's real rate (10 Hz, scaled by --rate), while a planner
// thread asks GetRegion every 100 ms. Reported per N: sustained frames/s and points/s (acked and
// integrated), ack latency (send -> durable ack) p50/p99, region-query latency p50/p99 under that
// load, and how far integration lagged behind the last frame. With estimate_on_client, the
// per-frame estimation cost on the robot's side is reported apart.
// Thread-safety: one call at a time (it starts its own server and threads).
#pragma once

#include <string>
#include <vector>

namespace mapserver::bench {

struct FleetBenchOptions {
  std::string data_dir;             // the shared data folder (kitti-tracking-0000 inside)
  std::vector<int> robots = {1, 2, 4};
  int frames_per_robot = 100;       // the sequence has 100 scans; more loop over it
  double rate = 1.0;                // 1 = real time (10 Hz)
  std::string estimator = "cnn";    // the server's dynamics.estimator (the full pipeline by default)
  int workers = 2;                  // pipeline.workers
  int estimate_workers = 0;         // pipeline.estimate_workers (0 = one per core)
  int pipeline_nice = 5;            // pipeline.nice
  double flush_interval_s = 5.0;    // storage.flush_interval_s
  std::string model_dir;            // dynamics.model_dir ("" = the committed models)
  std::string ray_tracing = "end_cell";  // maps.ray_tracing (the server's default)
  bool cnn_output_block_in_cpp = true;   // dynamics.cnn_output_block_in_cpp (the server's default)
  double query_period_s = 0.1;      // GetRegion cadence of the planner thread
  // The robots send probabilities estimated on their side (ScanFrame.probabilities) with the same
  // estimator, computed before the timed run (as robots with processors of their own would);
  // the server skips its estimator for them.
  bool estimate_on_client = false;
  // Every frame but each loop's first without its pose: the server localizes the robots in the
  // map (registration against its static cells, issue 20).
  bool poses_withheld = false;
  // storage.engine: "rocksdb" (the data folder's database) or "jetstream" (a nats-server with
  // JetStream started for the run, its CPU reported apart).
  std::string storage_engine = "rocksdb";
  // Fewer than 64: the robots carry a sensor of that many beams, their frames DERIVED from the
  // real HDL-64 ones by keeping every 64/beams-th ring; the server's (and the robots')
  // dynamics.range_image has one row per beam, so the per-sensor models are used.
  int beams = 64;
};

// Runs every robot count; prints JSON (as_json) or a table. Returns the process exit code
// (0 ok, 1 on a failure such as the data missing or a robot's stream failing).
int RunFleetBench(const FleetBenchOptions& options, bool as_json);

}  // namespace mapserver::bench
