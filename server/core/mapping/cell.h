// The state of one map cell (thesis ch. 6.3, 7.3.3) and the estimates derived from it.
//
// Most cells of a LiDAR map were only ever traversed by rays (one KITTI scan at 0.2 m touches
// ~900k cells, ~32k of them hit). Such a cell's stream of merged histograms since its last break
// is N copies of the miss histogram, so it is stored losslessly as a CompactCell of 8 bytes.
// A cell with hits in its current segment is a RichCell: a bounded window of recent merged
// histograms with their per-scan counts, plus running sums for the older part (DESIGN §5.5).
// Thread-safety: none; the owning Block serialises access.
#pragma once

#include <array>
#include <cmath>
#include <cstdint>
#include <memory>
#include <span>

#include "common/dynamic_probabilities.h"
#include "server/core/mapping/break_points.h"
#include "server/core/mapping/map_config.h"

namespace mapserver::mapping {

// Counts of one cell from one scan: misses (rays that passed through) and the length they
// travelled in the cell, and the hits (beam endpoints) with their dynamic probabilities.
struct ScanCellUpdate {
  ScanAccumulator acc;   // hits, misses, sum_p, sum_log_p
  float length_m = 0.f;  // total length travelled through the cell by the misses
};

// A cell whose segment since its last break holds only misses.
struct CompactCell {
  float length_m = 0.f;  // R: length travelled by misses [m]
  uint16_t misses = 0;   // M
  uint16_t scans = 0;    // number of merged (miss-only) measurements since the last break

  // Largest count kept (0xFFFF marks a rich slot in Block).
  static constexpr double kMaxCount = 65534.0;
  // A compact cell of the given totals. Counts that do not fit are halved together with the
  // length until they do: every estimate of a miss-only cell depends on ratios only (M : R, and N
  // identical miss histograms), so a cell that has seen tens of thousands of misses keeps its
  // meaning in 8 bytes, and memory per cell stays bounded however long the map runs.
  static CompactCell Saturating(double misses, double scans, double length_m) {
    while (misses > kMaxCount || scans > kMaxCount) {
      misses = std::ceil(misses / 2);
      scans = std::ceil(scans / 2);
      length_m /= 2;
    }
    return {static_cast<float>(length_m), static_cast<uint16_t>(misses), static_cast<uint16_t>(scans)};
  }
};
static_assert(sizeof(CompactCell) == 8);

// Per-scan data kept beside each merged histogram of the window, so that totals after a break
// can be recomputed from the window alone.
struct ScanSide {
  float hits = 0.f;
  float misses = 0.f;
  float static_weight = 0.f;  // sum over hits of p_static (ch. 6.3 alpha contribution)
  float length_m = 0.f;
  uint32_t scan = 0;          // global scan index of the map
};

struct CellTotals {
  float hits = 0.f;
  float misses = 0.f;
  float static_weight = 0.f;
  float length_m = 0.f;
};

class RichCell {
 public:
  RichCell() = default;
  // Promotes a compact cell: its miss-only segment becomes the older summary.
  static RichCell FromCompact(const CompactCell& c, const MeasurementModel& model);
  // Rebuilds a cell from its persisted state (block_codec.h): the older summary, the totals,
  // the last break and the window. `window` and `side` have the same size, at most 255.
  static RichCell Restore(const OlderSummary& older, const CellTotals& totals,
                          uint32_t last_break_scan, std::span<const MergedMeasurement> window,
                          std::span<const ScanSide> side);

  RichCell(RichCell&&) noexcept = default;
  RichCell& operator=(RichCell&&) noexcept = default;

  // Appends this scan's merged measurement (eq. 7.2-7.4) and runs break detection (7.3.2).
  // Returns true when at least one break was detected.
  bool Push(const ScanCellUpdate& u, uint32_t scan, const MapConfig& config);

  // True when the segment since the last break has no hits: the cell can be compacted.
  bool MissOnly() const { return totals_.hits <= 0.f; }
  CompactCell ToCompact() const;

  const CellTotals& totals() const { return totals_; }
  uint32_t last_break_scan() const { return last_break_scan_; }
  uint32_t segment_count() const { return older_.count + size_; }
  // Mean merged histogram since the last break (eq. 7.10), kept up to date by every change of
  // the segment, so that readers (region queries, many cells each) need not walk the window.
  const Histogram4& MeanHistogram() const { return mean_; }
  std::span<const MergedMeasurement> window() const;
  std::span<const ScanSide> window_side() const;
  const OlderSummary& older() const { return older_; }
  size_t HeapBytes() const;

 private:
  void Reserve(uint32_t capacity);
  void DropFront(uint32_t n);  // drops the first n window entries (after a break)
  void RecomputeTotals();
  void UpdateMean();  // mean_ from older_ and the window

  OlderSummary older_;
  CellTotals totals_;
  Histogram4 mean_{};
  // One allocation: capacity_ MergedMeasurement followed by capacity_ ScanSide.
  std::unique_ptr<std::byte[]> buffer_;
  uint32_t last_break_scan_ = 0;
  uint8_t size_ = 0;
  uint8_t capacity_ = 0;
};

// What a reader gets for one cell.
struct CellEstimate {
  float reflectance = 0.f;  // by the map's configured method
  float reflectance_reflection = 0.f;
  float reflectance_decay = 0.f;
  float reflectance_histogram = 0.f;
  float reflectance_static = 0.f;  // ch. 6 static-only estimate
  Histogram4 histogram{};          // eq. 7.10, over {static, movable, moving, miss}
  DynamicProbabilities types;      // histogram without the miss bin, renormalised
  DynamicType most_likely = DynamicType::kStatic;
  uint32_t last_break_scan = 0;
  float hits = 0.f;
  float misses = 0.f;
};

CellEstimate EstimateRich(const RichCell& c, const MapConfig& config);

// What a region filter reads of a rich cell: the reflectance and most likely type of its
// EstimateRich, computed by the same code. A block keeps one per rich cell in a dense list
// (Block::ForEachRichCellIf), so that a region read does not load every rich cell it rejects.
struct RichFilterKey {
  float reflectance = 0.f;
  DynamicType most_likely = DynamicType::kStatic;
};
RichFilterKey FilterKeyOf(const RichCell& c, const MapConfig& config);
// Whether a cell with this key has reflectance >= min_reflectance and a most likely type in
// type_mask (bit i: DynamicType(i)).
inline bool KeyPassesFilter(const RichFilterKey& key, float min_reflectance, uint8_t type_mask) {
  return key.reflectance >= min_reflectance && ((type_mask >> static_cast<int>(key.most_likely)) & 1u) != 0;
}
// KeyPassesFilter(FilterKeyOf(c, config), min_reflectance, type_mask).
bool RichPassesFilter(const RichCell& c, const MapConfig& config, float min_reflectance,
                      uint8_t type_mask);
CellEstimate EstimateCompact(const CompactCell& c, const MapConfig& config);

// The merged histogram of a miss-only scan, eta(eps_h, eps_h, eps_h, 1).
Histogram4 MissHistogram(const MeasurementModel& model);

}  // namespace mapserver::mapping
