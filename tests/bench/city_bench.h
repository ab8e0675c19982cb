// `mapbench city`: a map several times its memory budget (maps.memory_budget_bytes) built from
// the real kitti-tracking-0000 frames laid end to end along a straight line (lap k is the real
// drive moved k * lap_offset_m east: the path is synthetic, every scan in it is real), then lap 0
// driven again (a revisit: integration into blocks long evicted). The same frames go into a
// second map without a budget. Both run through a MapRuntime on RocksDB in a fresh /tmp folder,
// with its background flush, as the server runs them.
//
// Reports: the map's size against the budget; the process RSS the whole run (sampled every
// 20 ms) above the RSS before the map was created, against the budget; ms per frame of both
// runs; block loads and evictions; region query ms (p50/p99) on evicted ("cold") regions and
// the same regions again once resident, and on the unbounded map; and whether both maps hold
// the same blocks byte for byte (EncodeBlock).
// Thread-safety: one call at a time.
#pragma once

#include <cstdint>
#include <string>

namespace mapserver::bench {

struct CityBenchOptions {
  std::string data_dir;        // the shared data folder (kitti-tracking-0000 inside)
  int laps = 8;                // copies of the drive, end to end
  int frames_per_lap = 100;    // real frames of each lap (the sequence has 100)
  double lap_offset_m = 120.0; // east shift from one lap to the next
  int64_t budget_mb = 64;      // maps.memory_budget_bytes of the bounded run, MiB
  int queries = 40;            // region queries of each kind
  double flush_interval_s = 1.0;
};

// Prints JSON (as_json) or a short table; returns the process exit code (0 ok, 1 on a failure,
// 2 when the two maps differ).
int RunCityBench(const CityBenchOptions& options, bool as_json);

}  // namespace mapserver::bench
