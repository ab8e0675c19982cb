// Mapping evaluations of thesis ch. 6.4 and 7.4.5 on a sequence of labelled scans (real
// kitti-tracking-0000 or the synthetic street):
//  - actuality (ch. 7.4.5.1, Fig. 7.12 / 7.15): after integrating scan N into the map M_N of each
//    method, the fraction of the occupied / free cells of the ground truth map of scan N (an
//    all-data map of scan N alone) that M_N represents with the same occupancy (reflectance
//    threshold 0.5);
//  - static environment (ch. 7.4.5.2, Fig. 7.14): the fraction of the occupied cells of a map of
//    only the static-labelled measurements of scans 1..N that are occupied in M_N;
//  - dynamic cells removed (ch. 6.4): the fraction of cells holding movable/moving-labelled points
//    whose reflectance in a static-only map (MapMode::kStaticOnly) is below 0.5, for the map built
//    with the measurement source and for one built with every point static;
//  - break delays (synthetic scene): for cells of objects that change at a known scan, when the
//    entropy and probabilistic maps detect the change.
// Methods (ch. 7.4.5): all_data, last_scan, last_3_scans, entropy, probabilistic.
//
// Thread-safety: RunActuality is reentrant; it uses `threads` worker threads internally.
#pragma once

#include <cstdint>
#include <nlohmann/json.hpp>
#include <span>
#include <string>
#include <vector>

#include "server/core/mapping/map_config.h"
#include "server/core/mapping/multi_class_map.h"
#include "tests/eval/eval_scans.h"

namespace mapserver::eval {

using mapping::CellIndex;

// Cells to follow: those hit by `object` during scans [from_scan, to_scan] (1-based, inclusive),
// never by it at other scans and never by any other object. The world in them changes at
// `change_scan`.
struct TrackedGroupSpec {
  std::string name;
  int object = -1;
  int from_scan = 1;
  int to_scan = 1;
  int change_scan = 1;
  bool ends_free = false;  // the object left (cells should end free) or arrived (occupied)
};

struct ActualityOptions {
  // Voxel size, ranges, measurement model, reflectance method; breaks are set per method.
  mapping::MapConfig map;
  float p0 = 0.5f;
  mapping::BreakMethod entropy_method = mapping::kDefaultEntropyMethod;
  double gt_radius_m = 40.0;  // ground truth cells farther from the sensor are not compared
  // Fig. 7.14 as the thesis: the M_N compared with the static map use only labelled points.
  // When every point is labelled the main maps are used.
  bool fig714_labelled_only = true;
  // Fig. 7.14 and ch. 6.4 (three more maps); off: actuality and break delays only.
  bool static_evaluations = true;
  std::vector<TrackedGroupSpec> tracked;
  int detect_within_scans = 3;
  int threads = 2;
  bool progress = false;  // a line per scan on stderr
};

struct TrackedCellResult {
  CellIndex cell;
  std::vector<uint32_t> detections;  // scans at which a break was detected in the cell
  uint32_t last_break_scan = 0;      // first scan of the cell's segment at the end
  bool occupied_before = false;  // occupied in the ground truth map of scan change_scan - 1
  bool occupied_at_end_in_ground_truth = false;  // ... of the last scan
  bool map_occupied_before = false;  // occupied in the method's map after scan change_scan - 1
  float final_reflectance = 0.f;     // read from the map at the end
  // First scan >= change_scan since which the map shows the state after the change (free for a
  // car that left, occupied for one that arrived) at every scan; -1 when it does not at the end.
  int settled_since_scan = -1;
  bool shadow_matches_map = false;   // the break tracking cell agrees with the map's cell
};
struct TrackedGroupResult {
  TrackedGroupSpec spec;
  std::string method;
  std::vector<TrackedCellResult> cells;
};

struct ActualityResult {
  nlohmann::json json;
  std::vector<TrackedGroupResult> tracked;
};

// `scans` must carry probabilities (ApplySource) and, for tracked groups, object ids.
// INVALID_ARGUMENT for an empty sequence, a bad map config or tracked groups without object ids.
StatusOr<ActualityResult> RunActuality(std::span<const LabelledScan> scans, const ActualityOptions& options);

// Summary of one tracked group as printed in the JSON.
nlohmann::json TrackedGroupJson(const TrackedGroupResult& group, int detect_within_scans);

}  // namespace mapserver::eval
