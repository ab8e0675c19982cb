#include "tests/bench/city_bench.h"

#include <spdlog/spdlog.h>
#include <malloc.h>
#include <stdlib.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <random>
#include <string_view>
#include <thread>
#include <vector>

#include "readers/labelled_scans.h"
#include "server/core/mapping/block_codec.h"
#include "server/core/mapping/region_pages.h"
#include "server/data_dir.h"
#include "server/map_runtime.h"
#include "storage/ack_ledger.h"
#include "tests/bench/bench_stats.h"

namespace mapserver::bench {
namespace {

using Clock = std::chrono::steady_clock;
using nlohmann::json;

double MsSince(Clock::time_point t0) { return std::chrono::duration<double, std::milli>(Clock::now() - t0).count(); }

// VmRSS of this process [bytes].
size_t RssBytes() {
  std::ifstream status("/proc/self/status");
  std::string line;
  while (std::getline(status, line)) {
    if (line.rfind("VmRSS:", 0) == 0) return static_cast<size_t>(std::stoull(line.substr(6))) * 1024;
  }
  return 0;
}

// Bytes the heap has in use (mallinfo2 walks its free lists under its locks: not too often).
size_t HeapInUseBytes() {
  const struct mallinfo2 heap = mallinfo2();
  return heap.uordblks + heap.hblkhd;
}

// The largest RSS seen every 20 ms while it lives.
class RssSampler {
 public:
  RssSampler() : thread_([this] {
      uint64_t samples = 0;
      while (!stop_.load()) {
        const size_t rss = RssBytes();
        if (rss > max_.load()) max_ = rss;
        if (++samples % 10 == 0) {  // the heap every 10th sample only
          const size_t in_use = HeapInUseBytes();
          if (in_use > heap_max_.load()) heap_max_ = in_use;
        }
        std::this_thread::sleep_for(std::chrono::milliseconds(20));
      }
    }) {}
  ~RssSampler() {
    stop_ = true;
    thread_.join();
  }
  size_t max_bytes() const { return max_.load(); }
  // The most the heap had in use (mallinfo2) at one of the samples (every 200 ms).
  size_t heap_max_bytes() const { return heap_max_.load(); }

 private:
  std::atomic<bool> stop_{false};
  std::atomic<size_t> max_{0};
  std::atomic<size_t> heap_max_{0};
  std::thread thread_;
};

// What tells two encoded blocks apart: their length and CRC-32.
uint64_t BlockDigest(std::string_view bytes) { return (uint64_t{bytes.size()} << 32) | storage::Crc32(bytes); }

struct RunResult {
  double integrate_ms_per_frame = 0.0;
  size_t rss_before_bytes = 0;
  size_t rss_max_bytes = 0;
  size_t budget_used_max_bytes = 0;
  mapping::MapStats stats;
  std::vector<double> cold_query_ms, warm_query_ms;
  size_t cold_query_loads = 0;
  size_t warm_query_loads = 0;
  size_t heap_in_use_max_bytes = 0, heap_in_use_before_bytes = 0;
  size_t heap_in_use_bytes = 0, heap_free_bytes = 0, rss_end_bytes = 0;  // after the queries
  size_t query_cells = 0;
  std::map<mapping::BlockKey, uint64_t> block_hashes;
};

// The frame's sensor pose in lap `lap`.
Transform3d PoseInLap(const readers::LabelledScan& scan, int lap, double lap_offset_m) {
  Transform3d T = scan.T_map_sensor;
  T.translation().x() += lap * lap_offset_m;
  return T;
}

StatusOr<RunResult> RunCity(const CityBenchOptions& o, const std::vector<readers::LabelledScan>& frames,
                            size_t budget_bytes, const std::vector<Eigen::Vector3d>& query_centres) {
  char pattern[] = "/tmp/mapbench-city-XXXXXX";
  if (mkdtemp(pattern) == nullptr) return InternalError("mkdtemp failed");
  const std::string dir = pattern;
  RunResult result;
  {
    MapRuntime::Options options;
    options.data_dir = dir;
    options.flush_interval_s = o.flush_interval_s;
    options.memory_budget_bytes = budget_bytes;
    auto runtime = OpenDataDirRuntime(options);
    if (!runtime.ok()) return runtime.status();
    NewMap request;
    request.map_id = "city";
    request.origin = GeodeticOrigin{49.0, 8.4, 110.0};
    auto created = (*runtime)->CreateMap(request);
    if (!created.ok()) return created.status();
    auto handle = (*runtime)->FindMap("city");
    if (!handle.ok()) return handle.status();
    mapping::MultiClassMap& map = (*handle)->map();

    result.rss_before_bytes = RssBytes();
    result.heap_in_use_before_bytes = HeapInUseBytes();
    RssSampler rss;
    const auto t0 = Clock::now();
    size_t integrated = 0;
    const auto integrate = [&](int lap) {
      for (const readers::LabelledScan& scan : frames) {
        mapping::ScanInput in;
        in.points_sensor = scan.points_sensor;
        in.probabilities = scan.probabilities;
        in.T_map_sensor = PoseInLap(scan, lap, o.lap_offset_m);
        const mapping::IntegrationStats st = map.Integrate(in, 2);
        (*runtime)->OnIntegrated("city", st.scan, 0);
        ++integrated;
        if (const auto& budget = (*runtime)->memory_budget()) {
          result.budget_used_max_bytes = std::max(result.budget_used_max_bytes, budget->used_bytes());
        }
      }
    };
    for (int lap = 0; lap < o.laps; ++lap) integrate(lap);
    integrate(0);  // the revisit
    MAPSERVER_RETURN_IF_ERROR((*runtime)->Flush());
    result.integrate_ms_per_frame = MsSince(t0) / static_cast<double>(integrated);

    // Region queries, as the gRPC and HTTP handlers read them: 40 x 40 x 8 m around sensor
    // positions of the laps, in a shuffled order; each twice, the second time resident.
    map.TrimToBudget();
    for (const Eigen::Vector3d& c : query_centres) {
      mapping::RegionPageRequest q;
      q.min_m = c - Eigen::Vector3d(20, 20, 4);
      q.max_m = c + Eigen::Vector3d(20, 20, 4);
      q.filter.min_reflectance = 0.5f;
      q.max_cells = 1 << 20;
      const uint64_t loads_before = map.Stats().block_loads;
      auto t = Clock::now();
      const mapping::RegionPage cold = mapping::ReadRegionPage(map, q);
      result.cold_query_ms.push_back(MsSince(t));
      result.cold_query_loads += map.Stats().block_loads - loads_before;
      const uint64_t loads_between = map.Stats().block_loads;
      t = Clock::now();
      const mapping::RegionPage warm = mapping::ReadRegionPage(map, q);
      result.warm_query_ms.push_back(MsSince(t));
      result.warm_query_loads += map.Stats().block_loads - loads_between;
      result.query_cells += warm.cells.size();
      if (warm.cells.size() != cold.cells.size()) return InternalError("a region read twice gave two answers");
    }
    result.rss_max_bytes = rss.max_bytes();
    result.heap_in_use_max_bytes = rss.heap_max_bytes();
    const struct mallinfo2 heap = mallinfo2();
    result.heap_in_use_bytes = heap.uordblks + heap.hblkhd;
    result.heap_free_bytes = heap.fordblks;
    result.rss_end_bytes = RssBytes();
    result.stats = map.Stats();
    MAPSERVER_RETURN_IF_ERROR(map.ForEachBlock([&](const mapping::Block& b) {
      result.block_hashes[mapping::PackBlockKey(b.coord())] = BlockDigest(mapping::EncodeBlock(b));
    }));
    MAPSERVER_RETURN_IF_ERROR((*runtime)->Close());
  }
  std::error_code ec;
  std::filesystem::remove_all(dir, ec);
  return result;
}

json RunJson(const RunResult& r, size_t budget_bytes) {
  json j = {{"integrate_ms_per_frame", r.integrate_ms_per_frame},
            {"map_memory_bytes_end", r.stats.memory_bytes},
            {"blocks", r.stats.blocks},
            {"resident_blocks_end", r.stats.resident_blocks},
            {"known_cells", r.stats.known_cells},
            {"block_loads", r.stats.block_loads},
            {"block_evictions", r.stats.block_evictions},
            {"rss_before_map_bytes", r.rss_before_bytes},
            {"rss_max_bytes", r.rss_max_bytes},
            {"rss_growth_max_bytes", r.rss_max_bytes > r.rss_before_bytes ? r.rss_max_bytes - r.rss_before_bytes : 0},
            {"query_ms", LatencySummary(r.warm_query_ms)},
            {"cold_query_ms", LatencySummary(r.cold_query_ms)},
            {"cold_query_block_loads", r.cold_query_loads},
            {"query_block_loads", r.warm_query_loads},
            {"query_cells", r.query_cells},
            {"rss_end_bytes", r.rss_end_bytes},
            {"heap_in_use_end_bytes", r.heap_in_use_bytes},
            {"heap_in_use_max_bytes", r.heap_in_use_max_bytes},
            {"heap_in_use_before_map_bytes", r.heap_in_use_before_bytes},
            {"heap_free_end_bytes", r.heap_free_bytes}};
  if (budget_bytes > 0) {
    j["budget_bytes"] = budget_bytes;
    j["budget_used_max_bytes"] = r.budget_used_max_bytes;
    const double growth = static_cast<double>(j["rss_growth_max_bytes"].get<size_t>());
    j["rss_growth_over_budget_bytes"] = growth - static_cast<double>(budget_bytes);
  }
  return j;
}

}  // namespace

int RunCityBench(const CityBenchOptions& o, bool as_json) {
  spdlog::set_level(spdlog::level::warn);
  readers::KittiLoadOptions load;
  load.num_scans = o.frames_per_lap;
  load.remove_ground = false;  // the server keeps the ground
  auto frames = readers::LoadKittiTracking(o.data_dir + "/kitti-tracking-0000", load);
  if (!frames.ok()) {
    std::fprintf(stderr, "mapbench city: %s\n", frames.status().ToString().c_str());
    return 1;
  }
  std::vector<Eigen::Vector3d> centres;
  std::mt19937 rng(7);
  std::uniform_int_distribution<size_t> frame(0, frames->size() - 1);
  std::uniform_int_distribution<int> lap(0, o.laps - 1);
  for (int q = 0; q < o.queries; ++q) centres.push_back(PoseInLap((*frames)[frame(rng)], lap(rng), o.lap_offset_m).translation());

  const size_t budget = static_cast<size_t>(o.budget_mb) << 20;
  auto bounded = RunCity(o, *frames, budget, centres);
  if (!bounded.ok()) {
    std::fprintf(stderr, "mapbench city (bounded): %s\n", bounded.status().ToString().c_str());
    return 1;
  }
  auto unbounded = RunCity(o, *frames, 0, centres);
  if (!unbounded.ok()) {
    std::fprintf(stderr, "mapbench city (unbounded): %s\n", unbounded.status().ToString().c_str());
    return 1;
  }
  size_t different = 0;
  for (const auto& [key, hash] : unbounded->block_hashes) {
    const auto it = bounded->block_hashes.find(key);
    if (it == bounded->block_hashes.end() || it->second != hash) ++different;
  }
  different += bounded->block_hashes.size() > unbounded->block_hashes.size()
                   ? bounded->block_hashes.size() - unbounded->block_hashes.size()
                   : 0;
  const double map_over_budget =
      static_cast<double>(unbounded->stats.memory_bytes) / static_cast<double>(budget);
  const json out = {
      {"benchmark", "city"},
      {"data", "kitti-tracking-0000 (real HDL-64 scans, OXTS poses), laps laid end to end on a SYNTHETIC straight path"},
      {"laps", o.laps},
      {"frames_per_lap", frames->size()},
      {"frames", frames->size() * static_cast<size_t>(o.laps + 1)},
      {"lap_offset_m", o.lap_offset_m},
      {"flush_interval_s", o.flush_interval_s},
      {"map_bytes_unbounded", unbounded->stats.memory_bytes},
      {"map_over_budget", map_over_budget},
      {"bounded", RunJson(*bounded, budget)},
      {"unbounded", RunJson(*unbounded, 0)},
      {"blocks_compared", unbounded->block_hashes.size()},
      {"blocks_different", different},
      {"maps_identical", different == 0},
  };
  if (as_json) {
    std::printf("%s\n", out.dump(2).c_str());
  } else {
    std::printf("map %.0f MB = %.1fx budget; bounded RSS growth %.0f MB; blocks different %zu\n",
                static_cast<double>(unbounded->stats.memory_bytes) / 1e6, map_over_budget,
                static_cast<double>(out["bounded"]["rss_growth_max_bytes"].get<size_t>()) / 1e6, different);
  }
  return different == 0 ? 0 : 2;
}

}  // namespace mapserver::bench
