// `mapbench scaleout`: what adding a node buys. Two maps, one robot each replaying the real
// kitti-tracking-0000 frames, on cluster mode (storage.engine jetstream, nats-server started for
// the run), in two layouts with the same binary and config:
//   one_node:  one mapserver pinned to core 0 writes both maps;
//   two_nodes: two mapservers, node i pinned to core i, node i writes map i and takes its robot.
// Pinned as `taskset -a -p -c <core> <pid>` does (every thread, after the start). Reported per
// layout: frames/s integrated in all, ack p50/p99, CPU per frame of the nodes and of the
// nats-server; and the ratio of the two layouts' frames/s (the goal is 1.7 or more).
// The nats-server and the bench's robots are not pinned: on a 2-core machine they share the
// nodes' cores in both layouts.
#pragma once

#include <string>

namespace mapserver::bench {

struct ScaleOutBenchOptions {
  std::string data_dir;           // the shared data folder (kitti-tracking-0000 inside)
  int frames_per_map = 60;        // frames of each robot (the drive has 100; more loop over it)
  double rate = 1.0;              // each robot at 10 Hz times this
  std::string estimator = "cnn";  // dynamics.estimator of the nodes
  int nats_servers = 1;           // 1, or 3 clustered with 3 replicas
  double flush_interval_s = 5.0;  // storage.flush_interval_s of the nodes
  double refresh_interval_s = 1.0;  // storage.cluster_refresh_interval_s of the nodes
};

// Runs both layouts; prints JSON (as_json) or a line per layout. Returns the process exit code
// (0 ok, 1 on a failure: fewer than 2 usable cores, data missing, a node or robot failing).
int RunScaleOutBench(const ScaleOutBenchOptions& options, bool as_json);

}  // namespace mapserver::bench
