// Latency histograms and counters of a map's ingest pipeline, for /metrics (Prometheus
// histograms: cumulative buckets by upper bound, sum and count).
// Thread-safety: Observe and Read may be called from any thread.
#pragma once

#include <array>
#include <cstdint>
#include <mutex>

namespace mapserver {

class LatencyHistogram {
 public:
  // Upper bounds of the buckets [s]; a last bucket (+Inf) holds everything above.
  static constexpr std::array<double, 13> kBoundsS = {0.005, 0.01, 0.025, 0.05, 0.075, 0.1, 0.15,
                                                      0.2,   0.3,  0.5,   1.0,  2.5,   10.0};
  struct Snapshot {
    std::array<uint64_t, kBoundsS.size() + 1> counts{};  // per bucket, not cumulative
    double sum_s = 0.0;
    uint64_t count = 0;
  };

  void Observe(double seconds) {
    size_t i = 0;
    while (i < kBoundsS.size() && seconds > kBoundsS[i]) ++i;
    std::lock_guard lock(mutex_);
    ++data_.counts[i];
    data_.sum_s += seconds;
    ++data_.count;
  }
  Snapshot Read() const {
    std::lock_guard lock(mutex_);
    return data_;
  }

 private:
  mutable std::mutex mutex_;
  Snapshot data_;  // guarded by mutex_
};

// One map's pipeline: wall time of each stage per frame, and what was integrated.
struct PipelineMetrics {
  LatencyHistogram estimate;               // pose + per-point dynamics (RobotPipeline::Prepare)
  LatencyHistogram integrate;              // map integration (CommitPreparedFrame)
  LatencyHistogram durable_to_integrated;  // from the frame's durable ack to its pose published
  std::mutex mutex;                        // guards the counters below
  uint64_t frames_integrated = 0;          // frames put into the map
  uint64_t points_integrated = 0;

  void CountIntegrated(uint64_t points) {
    std::lock_guard lock(mutex);
    ++frames_integrated;
    points_integrated += points;
  }
};

struct PipelineMetricsSnapshot {
  LatencyHistogram::Snapshot estimate, integrate, durable_to_integrated;
  uint64_t frames_integrated = 0;
  uint64_t points_integrated = 0;
};

inline PipelineMetricsSnapshot ReadPipelineMetrics(PipelineMetrics& m) {
  PipelineMetricsSnapshot s;
  s.estimate = m.estimate.Read();
  s.integrate = m.integrate.Read();
  s.durable_to_integrated = m.durable_to_integrated.Read();
  std::lock_guard lock(m.mutex);
  s.frames_integrated = m.frames_integrated;
  s.points_integrated = m.points_integrated;
  return s;
}

}  // namespace mapserver
