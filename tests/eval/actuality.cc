#include "tests/eval/actuality.h"

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <functional>
#include <memory>
#include <thread>
#include <unordered_map>
#include <utility>

#include "server/core/mapping/baselines.h"
#include "server/core/mapping/cell.h"

namespace mapserver::eval {
namespace {

using mapping::BreakMethod;
using mapping::CellEstimate;
using mapping::LastScansMap;
using mapping::MapConfig;
using mapping::MultiClassMap;
using mapping::ScanInput;
using nlohmann::json;

constexpr float kOccupied = 0.5f;  // reflectance threshold of ch. 6.4 and 7.4.5.1

uint64_t PackCell(const CellIndex& c) {
  constexpr int64_t kOffset = int64_t{1} << 20;
  return (static_cast<uint64_t>(c.x + kOffset) << 42) | (static_cast<uint64_t>(c.y + kOffset) << 21) |
         static_cast<uint64_t>(c.z + kOffset);
}

double Mean(const std::vector<double>& v) {
  if (v.empty()) return 0.0;
  double s = 0.0;
  for (double x : v) s += x;
  return s / static_cast<double>(v.size());
}

double Ratio(size_t num, size_t den) {
  return den == 0 ? 0.0 : static_cast<double>(num) / static_cast<double>(den);
}

json Round(const std::vector<double>& v) {
  json a = json::array();
  for (double x : v) a.push_back(std::round(x * 10000.0) / 10000.0);
  return a;
}

double SecondsSince(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

// Runs the tasks on up to `threads` threads (each task on one thread).
void RunParallel(const std::vector<std::function<void()>>& tasks, int threads) {
  std::atomic<size_t> next{0};
  const auto work = [&] {
    for (size_t i = next++; i < tasks.size(); i = next++) tasks[i]();
  };
  std::vector<std::thread> pool;
  for (int t = 1; t < threads && static_cast<size_t>(t) < tasks.size(); ++t) pool.emplace_back(work);
  work();
  for (std::thread& t : pool) t.join();
}

// A cell followed outside the map with the map's own cell logic, to see at which scans its
// breaks are detected (the map compacts a cell whose segment holds only misses and then forgets
// its last break).
struct Shadow {
  CellIndex cell;
  size_t group = 0;
  mapping::RichCell rich;
  std::vector<uint32_t> detections;
  bool occupied_before = false;         // in the ground truth map of scan change_scan - 1
  bool map_occupied_before = false;     // in this method's map after scan change_scan - 1
  int settled_since = -1;  // first scan since which the method map shows the state after the change
};

// One map of one method: a MultiClassMap, or a LastScansMap for the last-k baselines.
class MethodMap {
 public:
  static StatusOr<std::unique_ptr<MethodMap>> Create(std::string name, const MapConfig& config,
                                                     size_t last_k) {
    auto m = std::unique_ptr<MethodMap>(new MethodMap(std::move(name)));
    if (last_k > 0) {
      StatusOr<std::unique_ptr<LastScansMap>> last = LastScansMap::Create(config, last_k);
      if (!last.ok()) return last.status();
      m->last_ = std::move(*last);
    } else {
      StatusOr<std::unique_ptr<MultiClassMap>> map = MultiClassMap::Create(config);
      if (!map.ok()) return map.status();
      m->map_ = std::move(*map);
    }
    return m;
  }

  const std::string& name() const { return name_; }
  const MultiClassMap& map() const { return last_ ? last_->map() : *map_; }

  void AddShadow(const CellIndex& cell, size_t group) {
    by_block_[mapping::PackBlockKey(mapping::BlockOfCell(cell))].push_back(
        {mapping::LocalIndex(cell), shadows_.size()});
    Shadow s;
    s.cell = cell;
    s.group = group;
    shadows_.push_back(std::move(s));
  }
  std::vector<Shadow>& shadows() { return shadows_; }

  void Integrate(const ScanInput& in) {
    if (last_) {
      last_->Integrate(in);
      return;
    }
    if (shadows_.empty()) {
      map_->Integrate(in);
      return;
    }
    map_->Prepare(in, scratch_);
    const mapping::IntegrationStats stats = map_->Commit(scratch_);
    for (size_t i = 0; i < scratch_.block_count(); ++i) {
      auto it = by_block_.find(mapping::PackBlockKey(scratch_.CoordOfBlock(i)));
      if (it == by_block_.end()) continue;
      const mapping::ScanBlockUpdate update = scratch_.UpdateOfBlock(i);
      for (const auto& [local, index] : it->second) {
        if (((update.touched[local >> 6] >> (local & 63)) & 1u) == 0) continue;
        Shadow& s = shadows_[index];
        if (s.rich.Push(update.CellUpdate(local), stats.scan, map_->config())) {
          s.detections.push_back(stats.scan);
        }
      }
    }
  }

 private:
  explicit MethodMap(std::string name) : name_(std::move(name)) {}

  std::string name_;
  std::unique_ptr<MultiClassMap> map_;
  std::unique_ptr<LastScansMap> last_;
  mapping::ScanScratch scratch_;
  std::vector<Shadow> shadows_;
  std::unordered_map<mapping::BlockKey, std::vector<std::pair<uint32_t, size_t>>> by_block_;
};

struct MethodSpec {
  std::string name;
  BreakMethod method;
  size_t last_k;
};

StatusOr<std::vector<std::unique_ptr<MethodMap>>> MakeMethodMaps(const ActualityOptions& o) {
  const std::vector<MethodSpec> specs{{"all_data", BreakMethod::kNone, 0},
                                      {"last_scan", BreakMethod::kNone, 1},
                                      {"last_3_scans", BreakMethod::kNone, 3},
                                      {"entropy", o.entropy_method, 0},
                                      {"probabilistic", BreakMethod::kProbabilistic, 0}};
  std::vector<std::unique_ptr<MethodMap>> maps;
  for (const MethodSpec& s : specs) {
    MapConfig c = o.map;
    c.mode = mapping::MapMode::kMultiClass;
    c.breaks = {s.method, o.p0};
    // The ground truth map (last_scan) is always traced ray by ray, so that --ray-tracing end_cell
    // measures what bundling does to the other maps.
    if (s.last_k == 1) c.ray_tracing = mapping::RayTracing::kEveryRay;
    StatusOr<std::unique_ptr<MethodMap>> m = MethodMap::Create(s.name, c, s.last_k);
    if (!m.ok()) return m.status();
    maps.push_back(std::move(*m));
  }
  return maps;
}

// Indices into MakeMethodMaps: last_scan is the ground truth map; the break methods (entropy,
// probabilistic) follow from kFirstBreakMethod on.
constexpr size_t kLastScan = 1;
constexpr size_t kFirstBreakMethod = 3;

// Points (and probabilities) of a scan that pass `keep`.
struct FilteredInput {
  std::vector<PointXYZI> points;
  std::vector<DynamicProbabilities> probabilities;
};
template <typename Keep>
FilteredInput Filter(const LabelledScan& s, bool with_probabilities, Keep keep) {
  FilteredInput f;
  for (size_t i = 0; i < s.points_sensor.size(); ++i) {
    if (!keep(i)) continue;
    f.points.push_back(s.points_sensor[i]);
    if (with_probabilities) f.probabilities.push_back(s.probabilities[i]);
  }
  return f;
}

ScanInput InputOf(std::span<const PointXYZI> points, std::span<const DynamicProbabilities> probs,
                  const Transform3d& T) {
  ScanInput in;
  in.points_sensor = points;
  in.probabilities = probs;
  in.T_map_sensor = T;
  return in;
}

bool IsOccupied(const std::optional<CellEstimate>& e) { return e && e->reflectance >= kOccupied; }

// Per method the fraction series of one comparison.
struct Series {
  std::vector<std::vector<double>> occupied;  // [method][scan]
  std::vector<std::vector<double>> free;
};

}  // namespace

json TrackedGroupJson(const TrackedGroupResult& g, int within) {
  const int change = g.spec.change_scan;
  size_t evaluated = 0, detected_within = 0, with_detection = 0, ends_right = 0, last_within = 0,
         mismatches = 0, occupied_before = 0;
  std::vector<double> delays, last_offsets, settle_delays;
  size_t never_settled = 0, map_occupied_before = 0;
  for (const TrackedCellResult& c : g.cells) {
    occupied_before += c.occupied_before ? 1 : 0;
    mismatches += c.shadow_matches_map ? 0 : 1;
    // A car that left: the cells occupied in the ground truth just before the change; a car that
    // arrived: the cells occupied in the ground truth at the end.
    if (!(g.spec.ends_free ? c.occupied_before : c.occupied_at_end_in_ground_truth)) continue;
    ++evaluated;
    map_occupied_before += c.map_occupied_before ? 1 : 0;
    const auto first = std::find_if(c.detections.begin(), c.detections.end(),
                                    [&](uint32_t d) { return static_cast<int>(d) >= change; });
    if (first != c.detections.end()) {
      ++with_detection;
      const int delay = static_cast<int>(*first) - change;
      delays.push_back(delay);
      if (delay <= within) ++detected_within;
    }
    const int offset = static_cast<int>(c.last_break_scan) - change;
    last_offsets.push_back(offset);
    if (std::abs(offset) <= within) ++last_within;
    if (c.settled_since_scan < 0) {
      ++never_settled;
    } else {
      settle_delays.push_back(c.settled_since_scan - change);
    }
    const bool is_free = c.final_reflectance < kOccupied;
    if (is_free == g.spec.ends_free) ++ends_right;
  }
  json j = {{"method", g.method},
            {"object", g.spec.name},
            {"true_change_scan", change},
            {"cells", g.cells.size()},
            {"cells_occupied_before_change", occupied_before},
            {"cells_evaluated", evaluated},
            {"evaluated", g.spec.ends_free ? "cells occupied in the ground truth map of scan change-1"
                                           : "cells occupied in the ground truth map of the last scan"},
            {"fraction_occupied_in_map_before_change", Ratio(map_occupied_before, evaluated)},
            {"fraction_break_detected_within", Ratio(detected_within, evaluated)},
            {"within_scans", within},
            {"cells_without_break_after_change", evaluated - with_detection},
            {"mean_detection_delay_scans", Mean(delays)},
            {"mean_last_break_minus_true_change_scans", Mean(last_offsets)},
            {"fraction_last_break_within", Ratio(last_within, evaluated)},
            {g.spec.ends_free ? "fraction_ending_free" : "fraction_ending_occupied", Ratio(ends_right, evaluated)},
            {g.spec.ends_free ? "mean_scans_until_free_for_good" : "mean_scans_until_occupied_for_good",
             Mean(settle_delays)},
            {"cells_never_settled", never_settled},
            {"shadow_cells_disagreeing_with_map", mismatches}};
  return j;
}

StatusOr<ActualityResult> RunActuality(std::span<const LabelledScan> scans, const ActualityOptions& o) {
  if (scans.empty()) return InvalidArgumentError("actuality: no scans");
  if (Status s = o.map.Validate(); !s.ok()) return s;
  for (const LabelledScan& s : scans) {
    if (s.probabilities.size() != s.points_sensor.size()) {
      return InvalidArgumentError("actuality: scan " + std::to_string(s.index) + " has no probabilities");
    }
    if (!o.tracked.empty() && s.object.size() != s.points_sensor.size()) {
      return InvalidArgumentError("actuality: tracked groups need object ids per point");
    }
  }
  const auto t_start = std::chrono::steady_clock::now();

  StatusOr<std::vector<std::unique_ptr<MethodMap>>> main_or = MakeMethodMaps(o);
  if (!main_or.ok()) return main_or.status();
  std::vector<std::unique_ptr<MethodMap>> maps = std::move(*main_or);
  const size_t num_methods = maps.size();

  bool all_labelled = true;
  for (const LabelledScan& s : scans) {
    all_labelled = all_labelled && std::all_of(s.labelled.begin(), s.labelled.end(), [](uint8_t l) { return l != 0; });
  }
  const bool separate_fig714 = o.static_evaluations && o.fig714_labelled_only && !all_labelled;
  std::vector<std::unique_ptr<MethodMap>> labelled_maps;
  if (separate_fig714) {
    StatusOr<std::vector<std::unique_ptr<MethodMap>>> l = MakeMethodMaps(o);
    if (!l.ok()) return l.status();
    labelled_maps = std::move(*l);
  }

  MapConfig static_config = o.map;
  static_config.mode = mapping::MapMode::kMultiClass;
  static_config.breaks.method = BreakMethod::kNone;
  std::unique_ptr<MultiClassMap> static_map = std::move(*MultiClassMap::Create(static_config));
  MapConfig static_only = o.map;
  static_only.mode = mapping::MapMode::kStaticOnly;
  std::unique_ptr<MultiClassMap> static_only_source = std::move(*MultiClassMap::Create(static_only));
  std::unique_ptr<MultiClassMap> static_only_all_static = std::move(*MultiClassMap::Create(static_only));

  const MultiClassMap& geometry = *static_map;  // any map: only CellOfPoint is used

  // Tracked cells: per cell the objects that ever hit it.
  if (!o.tracked.empty()) {
    std::unordered_map<uint64_t, uint32_t> objects_of_cell;
    struct GroupCell {
      CellIndex cell;
      bool outside = false;  // also hit by the group's object outside [from_scan, to_scan]
    };
    std::vector<std::unordered_map<uint64_t, GroupCell>> group_cells(o.tracked.size());
    for (const LabelledScan& s : scans) {
      const int scan = s.index + 1;
      for (size_t i = 0; i < s.points_sensor.size(); ++i) {
        const PointXYZI& p = s.points_sensor[i];
        const CellIndex c = geometry.CellOfPoint(s.T_map_sensor * Eigen::Vector3d(p.x, p.y, p.z));
        const uint64_t key = PackCell(c);
        objects_of_cell[key] |= 1u << static_cast<unsigned>(s.object[i]);
        for (size_t g = 0; g < o.tracked.size(); ++g) {
          const TrackedGroupSpec& spec = o.tracked[g];
          if (s.object[i] != spec.object) continue;
          GroupCell& gc = group_cells[g][key];
          gc.cell = c;
          gc.outside = gc.outside || scan < spec.from_scan || scan > spec.to_scan;
        }
      }
    }
    for (size_t g = 0; g < o.tracked.size(); ++g) {
      std::vector<std::pair<uint64_t, GroupCell>> cells(group_cells[g].begin(), group_cells[g].end());
      std::sort(cells.begin(), cells.end(), [](const auto& a, const auto& b) { return a.first < b.first; });
      for (const auto& [key, gc] : cells) {
        if (gc.outside || objects_of_cell[key] != (1u << static_cast<unsigned>(o.tracked[g].object))) continue;
        for (size_t m = kFirstBreakMethod; m < num_methods; ++m) maps[m]->AddShadow(gc.cell, g);
      }
    }
  }

  Series actuality{std::vector<std::vector<double>>(num_methods), std::vector<std::vector<double>>(num_methods)};
  std::vector<double> prob_refl_occ, prob_refl_free, prob_decay_occ, prob_decay_free;
  std::vector<std::vector<double>> fig714(num_methods);
  std::vector<double> gt_occupied_cells, gt_free_cells, static_occupied_cells;
  // ch. 6.4 ground truth: bit 0 static, bit 1 movable, bit 2 moving labelled points in the cell.
  std::unordered_map<uint64_t, std::pair<CellIndex, uint8_t>> labelled_cells;
  double integrate_s = 0.0, compare_s = 0.0;
  const double r2 = o.gt_radius_m * o.gt_radius_m;
  const double block_half_diag = 0.5 * std::sqrt(3.0) * mapping::kBlockSide * o.map.voxel_size_m;

  for (const LabelledScan& s : scans) {
    const int scan = s.index + 1;
    const auto t0 = std::chrono::steady_clock::now();
    const ScanInput full = InputOf(s.points_sensor, s.probabilities, s.T_map_sensor);
    const FilteredInput statics = Filter(s, false, [&](size_t i) {
      return s.labelled[i] && s.truth[i] == DynamicType::kStatic;
    });
    FilteredInput labelled;
    if (separate_fig714) labelled = Filter(s, true, [&](size_t i) { return s.labelled[i] != 0; });
    const ScanInput labelled_in = InputOf(labelled.points, labelled.probabilities, s.T_map_sensor);

    std::vector<std::function<void()>> tasks;
    for (auto& m : maps) tasks.push_back([&m, &full] { m->Integrate(full); });
    for (auto& m : labelled_maps) tasks.push_back([&m, &labelled_in] { m->Integrate(labelled_in); });
    if (o.static_evaluations) {
      tasks.push_back([&] { static_map->Integrate(InputOf(statics.points, {}, s.T_map_sensor)); });
      tasks.push_back([&] { static_only_source->Integrate(full); });
      tasks.push_back([&] { static_only_all_static->Integrate(InputOf(s.points_sensor, {}, s.T_map_sensor)); });
    }
    // Longest first: the last-3 baseline integrates three scans.
    std::swap(tasks[0], tasks[2]);
    RunParallel(tasks, o.threads);
    integrate_s += SecondsSince(t0);

    const auto t1 = std::chrono::steady_clock::now();
    // Actuality: every cell of the ground truth map within the radius.
    const MultiClassMap& gt = maps[kLastScan]->map();
    const Eigen::Vector3d sensor = s.T_map_sensor.translation();
    size_t gt_occ = 0, gt_free = 0, refl_occ = 0, refl_free = 0, decay_occ = 0, decay_free = 0;
    std::vector<size_t> agree_occ(num_methods, 0), agree_free(num_methods, 0);
    MAPSERVER_RETURN_IF_ERROR(gt.ForEachBlock([&](const mapping::Block& b) {
      const Eigen::Vector3d block_centre =
          gt.CellCenter({b.coord().x * mapping::kBlockSide, b.coord().y * mapping::kBlockSide,
                         b.coord().z * mapping::kBlockSide})
              .cast<double>() +
          Eigen::Vector3d::Constant(0.5 * (mapping::kBlockSide - 1) * o.map.voxel_size_m);
      if ((block_centre - sensor).norm() > o.gt_radius_m + block_half_diag) return;
      b.ForEachCell(gt.config(), [&](uint32_t local, const CellEstimate& e) {
        const CellIndex c = mapping::CellOfLocal(b.coord(), local);
        if ((gt.CellCenter(c).cast<double>() - sensor).squaredNorm() > r2) return;
        const bool occ = e.reflectance >= kOccupied;
        (occ ? gt_occ : gt_free)++;
        for (size_t m = 0; m < num_methods; ++m) {
          std::optional<CellEstimate> me;
          if (m == kLastScan) {
            me = e;  // the ground truth map itself (the same all-data map of scan N alone)
          } else {
            me = maps[m]->map().ReadCell(c);
          }
          if (!me) continue;
          const bool mocc = me->reflectance >= kOccupied;
          if (occ && mocc) ++agree_occ[m];
          if (!occ && !mocc) ++agree_free[m];
          if (m == num_methods - 1) {  // probabilistic: the other reflectance estimates (Fig. 7.15)
            const bool r_occ = me->reflectance_reflection >= kOccupied;
            const bool d_occ = me->reflectance_decay >= kOccupied;
            refl_occ += occ && r_occ;
            refl_free += !occ && !r_occ;
            decay_occ += occ && d_occ;
            decay_free += !occ && !d_occ;
          }
        }
      });
    }));
    gt_occupied_cells.push_back(static_cast<double>(gt_occ));
    gt_free_cells.push_back(static_cast<double>(gt_free));
    for (size_t m = 0; m < num_methods; ++m) {
      actuality.occupied[m].push_back(Ratio(agree_occ[m], gt_occ));
      actuality.free[m].push_back(Ratio(agree_free[m], gt_free));
    }
    prob_refl_occ.push_back(Ratio(refl_occ, gt_occ));
    prob_refl_free.push_back(Ratio(refl_free, gt_free));
    prob_decay_occ.push_back(Ratio(decay_occ, gt_occ));
    prob_decay_free.push_back(Ratio(decay_free, gt_free));

    if (o.static_evaluations) {
      // Fig. 7.14: occupied cells of the static map, all of them.
      const auto& fig_maps = separate_fig714 ? labelled_maps : maps;
      size_t static_occ = 0;
      std::vector<size_t> fig_agree(num_methods, 0);
      MAPSERVER_RETURN_IF_ERROR(static_map->ForEachBlock([&](const mapping::Block& b) {
        b.ForEachCell(static_map->config(), [&](uint32_t local, const CellEstimate& e) {
          if (e.reflectance < kOccupied) return;
          ++static_occ;
          const CellIndex c = mapping::CellOfLocal(b.coord(), local);
          for (size_t m = 0; m < num_methods; ++m) fig_agree[m] += IsOccupied(fig_maps[m]->map().ReadCell(c));
        });
      }));
      static_occupied_cells.push_back(static_cast<double>(static_occ));
      for (size_t m = 0; m < num_methods; ++m) fig714[m].push_back(Ratio(fig_agree[m], static_occ));

      // ch. 6.4 ground truth cells.
      for (size_t i = 0; i < s.points_sensor.size(); ++i) {
        if (!s.labelled[i]) continue;
        const PointXYZI& p = s.points_sensor[i];
        const double range = std::sqrt(static_cast<double>(p.x * p.x + p.y * p.y + p.z * p.z));
        if (range < o.map.min_range_m || range > o.map.max_range_m) continue;  // not a hit in the map
        const CellIndex c = geometry.CellOfPoint(s.T_map_sensor * Eigen::Vector3d(p.x, p.y, p.z));
        auto& entry = labelled_cells[PackCell(c)];
        entry.first = c;
        entry.second |= static_cast<uint8_t>(1u << static_cast<unsigned>(s.truth[i]));
      }
    }

    // Tracked cells: occupancy in the ground truth map just before their change, and since when
    // the method's map shows the state after it.
    for (size_t m = kFirstBreakMethod; m < num_methods; ++m) {
      for (Shadow& sh : maps[m]->shadows()) {
        const TrackedGroupSpec& spec = o.tracked[sh.group];
        if (scan == spec.change_scan - 1) {
          sh.occupied_before = IsOccupied(gt.ReadCell(sh.cell));
          sh.map_occupied_before = IsOccupied(maps[m]->map().ReadCell(sh.cell));
        }
        if (scan >= spec.change_scan) {
          const bool settled = IsOccupied(maps[m]->map().ReadCell(sh.cell)) != spec.ends_free;
          if (!settled) {
            sh.settled_since = -1;
          } else if (sh.settled_since < 0) {
            sh.settled_since = scan;
          }
        }
      }
    }
    compare_s += SecondsSince(t1);
    if (o.progress) {
      std::fprintf(stderr, "scan %d/%zu: gt %zu occupied %zu free; probabilistic %.3f / %.3f; %.1f s\n", scan,
                   scans.size(), gt_occ, gt_free, actuality.occupied.back().back(),
                   actuality.free.back().back(), SecondsSince(t_start));
    }
  }

  ActualityResult result;
  json& out = result.json;
  json methods = json::object();
  for (size_t m = 0; m < num_methods; ++m) {
    methods[maps[m]->name()] = {{"occupied_mean", Mean(actuality.occupied[m])},
                                {"free_mean", Mean(actuality.free[m])},
                                {"occupied", Round(actuality.occupied[m])},
                                {"free", Round(actuality.free[m])}};
  }
  methods["last_scan"]["note"] = "the ground truth map itself: 1 by construction (as in the thesis)";
  out["actuality"] = {
      {"what", "fraction of the ground truth map's occupied / free cells (within gt_radius_m of the sensor) "
               "with the same occupancy in M_N (reflectance >= 0.5)"},
      {"ground_truth", "all-data map of scan N alone (histogram reflectance), i.e. the last_scan map"},
      {"gt_radius_m", o.gt_radius_m},
      {"gt_occupied_cells", Round(gt_occupied_cells)},
      {"gt_free_cells", Round(gt_free_cells)},
      {"methods", methods},
      {"probabilistic_by_reflectance", {
           {"histogram", {{"occupied_mean", Mean(actuality.occupied[num_methods - 1])},
                          {"free_mean", Mean(actuality.free[num_methods - 1])}}},
           {"reflection", {{"occupied_mean", Mean(prob_refl_occ)}, {"free_mean", Mean(prob_refl_free)},
                           {"occupied", Round(prob_refl_occ)}, {"free", Round(prob_refl_free)}}},
           {"decay_rate", {{"occupied_mean", Mean(prob_decay_occ)}, {"free_mean", Mean(prob_decay_free)},
                           {"occupied", Round(prob_decay_occ)}, {"free", Round(prob_decay_free)}}}}}};

  if (o.static_evaluations) {
    json fig = json::object();
    for (size_t m = 0; m < num_methods; ++m) {
      fig[maps[m]->name()] = {{"occupied_mean", Mean(fig714[m])}, {"occupied", Round(fig714[m])}};
    }
    out["fig7_14_static_map"] = {
        {"what", "fraction of the occupied cells of the map of the static-labelled measurements of scans 1..N "
                 "that are occupied in M_N"},
        {"method_maps_from", separate_fig714 ? "labelled points only (as the thesis, ch. 7.4.5.2)" : "all points"},
        {"static_map_occupied_cells", Round(static_occupied_cells)},
        {"methods", fig}};

    // ch. 6.4.
    size_t dyn = 0, movable_cells = 0, moving_cells = 0, mixed = 0, statics = 0;
    size_t removed_source = 0, removed_static = 0, movable_removed_source = 0, movable_removed_static = 0,
           moving_removed_source = 0, moving_removed_static = 0, kept_source = 0, kept_static = 0;
    for (const auto& [key, entry] : labelled_cells) {
      const auto [cell, flags] = entry;
      const bool is_static = flags & 1u, is_movable = flags & 2u, is_moving = flags & 4u;
      const bool gone_source = !IsOccupied(static_only_source->ReadCell(cell));
      const bool gone_static = !IsOccupied(static_only_all_static->ReadCell(cell));
      if (is_static && !is_movable && !is_moving) {
        ++statics;
        kept_source += !gone_source;
        kept_static += !gone_static;
        continue;
      }
      if (is_static) {
        ++mixed;
        continue;
      }
      ++dyn;
      removed_source += gone_source;
      removed_static += gone_static;
      if (is_movable && !is_moving) {
        ++movable_cells;
        movable_removed_source += gone_source;
        movable_removed_static += gone_static;
      } else if (is_moving && !is_movable) {
        ++moving_cells;
        moving_removed_source += gone_source;
        moving_removed_static += gone_static;
      }
    }
    out["ch6_4_dynamic_cells_removed"] = {
        {"what", "fraction of ground truth dynamic cells (hit by movable/moving-labelled points, never by a "
                 "static-labelled one) whose reflectance in a static-only map (MapMode::kStaticOnly) is < 0.5"},
        {"dynamic_cells", dyn},
        {"movable_only_cells", movable_cells},
        {"moving_only_cells", moving_cells},
        {"mixed_cells_excluded", mixed},
        {"static_cells", statics},
        {"with_measurement_source", {{"removed", Ratio(removed_source, dyn)},
                                     {"movable_removed", Ratio(movable_removed_source, movable_cells)},
                                     {"moving_removed", Ratio(moving_removed_source, moving_cells)},
                                     {"static_cells_kept", Ratio(kept_source, statics)}}},
        {"all_points_static", {{"removed", Ratio(removed_static, dyn)},
                               {"movable_removed", Ratio(movable_removed_static, movable_cells)},
                               {"moving_removed", Ratio(moving_removed_static, moving_cells)},
                               {"static_cells_kept", Ratio(kept_static, statics)}}},
        {"thesis", "95.66 % removed with dynamic probabilities vs 78.25 % with all points static (own parking lot data, 0.25 m)"}};
  }

  // Tracked groups.
  json tracked = json::array();
  for (size_t m = kFirstBreakMethod; m < num_methods; ++m) {
    std::vector<TrackedGroupResult> groups(o.tracked.size());
    for (size_t g = 0; g < o.tracked.size(); ++g) {
      groups[g].spec = o.tracked[g];
      groups[g].method = maps[m]->name();
    }
    for (const Shadow& sh : maps[m]->shadows()) {
      TrackedCellResult r;
      r.cell = sh.cell;
      r.detections = sh.detections;
      r.last_break_scan = sh.rich.last_break_scan();
      r.occupied_before = sh.occupied_before;
      r.map_occupied_before = sh.map_occupied_before;
      r.settled_since_scan = sh.settled_since;
      r.occupied_at_end_in_ground_truth = IsOccupied(maps[kLastScan]->map().ReadCell(sh.cell));
      const std::optional<CellEstimate> e = maps[m]->map().ReadCell(sh.cell);
      r.final_reflectance = e ? e->reflectance : 0.f;
      const CellEstimate shadow_estimate = mapping::EstimateRich(sh.rich, maps[m]->map().config());
      r.shadow_matches_map = e && std::fabs(shadow_estimate.reflectance - e->reflectance) < 1e-4f &&
                             shadow_estimate.hits == e->hits;
      groups[sh.group].cells.push_back(r);
    }
    for (TrackedGroupResult& g : groups) {
      tracked.push_back(TrackedGroupJson(g, o.detect_within_scans));
      result.tracked.push_back(std::move(g));
    }
  }
  if (!o.tracked.empty()) out["break_delays"] = tracked;

  const mapping::MapStats st = maps[num_methods - 1]->map().Stats();
  out["runtime"] = {{"seconds", SecondsSince(t_start)},
                    {"integrate_seconds", integrate_s},
                    {"compare_seconds", compare_s},
                    {"probabilistic_map_bytes", st.memory_bytes},
                    {"probabilistic_map_known_cells", st.known_cells}};
  return result;
}

}  // namespace mapserver::eval
