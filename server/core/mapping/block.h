// One block of kBlockSide^3 cells of a MultiClassMap: the unit of storage, locking and region
// queries. Only known cells take memory: a bitmap marks them and their slots are stored in
// bitmap-rank order. A slot is either a CompactCell (8 bytes) or an index into the block's pool
// of RichCells.
// Thread-safety: not synchronised itself; MultiClassMap holds `mutex()` (exclusive to write,
// shared to read) around every use.
#pragma once

#include <array>
#include <bit>
#include <cstdint>
#include <cstring>
#include <shared_mutex>
#include <span>
#include <utility>
#include <vector>

#include "server/core/mapping/cell.h"
#include "server/core/mapping/keys.h"

namespace mapserver::mapping {

// Misses one cell collected from one scan.
struct MissAccumulator {
  float misses = 0.f;
  float length_m = 0.f;
};

// What one scan did to one block: per cell the misses, and the hits with their probabilities.
struct ScanBlockUpdate {
  const MissAccumulator* cells = nullptr;     // kBlockCells entries
  const uint16_t* hit_slot = nullptr;         // kBlockCells entries, kNoHit or index into hits
  std::span<const ScanAccumulator> hits;      // hits, sum_p, sum_log_p (misses unused)
  std::array<uint64_t, kBitmapWords> touched{};  // cells with misses or hits
  static constexpr uint16_t kNoHit = 0xFFFF;

  ScanCellUpdate CellUpdate(uint32_t local) const {
    ScanCellUpdate u;
    const uint16_t h = hit_slot[local];
    if (h != kNoHit) u.acc = hits[h];
    u.acc.misses = static_cast<uint32_t>(cells[local].misses);
    u.length_m = cells[local].length_m;
    return u;
  }
  size_t CountTouched() const {
    size_t n = 0;
    for (uint64_t w : touched) n += static_cast<size_t>(std::popcount(w));
    return n;
  }
};

class Block {
 public:
  explicit Block(BlockCoord coord) : coord_(coord) {}

  const BlockCoord& coord() const { return coord_; }
  std::shared_mutex& mutex() const { return mutex_; }
  // Map version of the last scan that changed this block (0: never).
  uint64_t version() const { return version_; }
  uint32_t last_scan() const { return last_scan_; }

  // Applies one scan's updates of this block. Returns the number of cells in which a break
  // point was detected.
  uint32_t Apply(const ScanBlockUpdate& update, uint32_t scan, uint64_t version,
                 const MapConfig& config);

  // Calls f(local_index, estimate) for every known cell, in local index order.
  template <typename F>
  void ForEachCell(const MapConfig& config, F&& f) const {
    ForEachCellIf(
        config, [](uint32_t) { return true; }, [](const RichCell&) { return true; }, std::forward<F>(f));
  }
  // Calls f(local_index, estimate) for the known cells for which accept(local_index) is true, in
  // local index order, leaving out rich cells for which accept_rich(cell) is false. The estimate
  // is computed only for the cells passed to f. (A read that leaves out compact cells too, the
  // usual region read, takes ForEachRichCellIf.)
  template <typename Accept, typename AcceptRich, typename F>
  void ForEachCellIf(const MapConfig& config, Accept&& accept, AcceptRich&& accept_rich, F&& f) const {
    ForEachKnownSlot([&](uint32_t local, const Slot& slot) {
      if (!accept(local)) return;
      if (slot.is_rich() && !accept_rich(rich_[slot.rich_index()])) return;
      f(local, EstimateSlot(slot, config));
    });
  }
  // Calls f(local_index, estimate) for the rich cells whose filter key passes accept_key(key) and
  // for which accept(local_index) is true, in local index order: what ForEachCellIf gives without
  // compact cells, reading the dense list of rich cells and their keys instead of every slot and
  // every rich cell.
  template <typename Accept, typename AcceptKey, typename F>
  void ForEachRichCellIf(const MapConfig& config, Accept&& accept, AcceptKey&& accept_key, F&& f) const {
    for (const RichEntry& e : rich_order_) {
      if (!accept_key(e.key) || !accept(e.local)) continue;
      f(static_cast<uint32_t>(e.local), EstimateRich(rich_[e.index], config));
    }
  }
  bool Knows(uint32_t local) const { return (known_[local >> 6] >> (local & 63)) & 1u; }
  // Estimate of a known cell (call only when Knows(local)).
  CellEstimate Estimate(uint32_t local, const MapConfig& config) const {
    return EstimateSlot(slots_[Rank(local)], config);
  }

  // Replaces this block's cells, version and last scan by those of `other` (same coordinates;
  // `other` is left empty). For recovery (MultiClassMap::RestoreBlock); needs the lock exclusive.
  void TakeStateFrom(Block& other);

  size_t known_cells() const { return slots_.size(); }
  size_t rich_cells() const { return rich_.size() - free_rich_.size(); }
  size_t MemoryBytes() const;

 private:
  friend struct BlockCodecAccess;  // block_codec.cc reads and rebuilds the exact state

  // A compact cell, or (scans == kRichMarker) the index of a rich cell in length bits.
  struct Slot {
    CompactCell compact;
    bool is_rich() const { return compact.scans == kRichMarker; }
    uint32_t rich_index() const {
      uint32_t i;
      std::memcpy(&i, &compact.length_m, sizeof(i));
      return i;
    }
    static Slot Rich(uint32_t index) {
      Slot s;
      std::memcpy(&s.compact.length_m, &index, sizeof(index));
      s.compact.scans = kRichMarker;
      return s;
    }
  };
  static constexpr uint16_t kRichMarker = 0xFFFF;
  // A rich cell in rich_order_: its local index, filter key and index in rich_.
  struct RichEntry {
    uint16_t local = 0;
    RichFilterKey key;
    uint32_t index = 0;
  };
  static_assert(kBlockCells <= 65536, "RichEntry::local is 16 bits");

  // Calls f(local_index, slot) for every known cell, in local index order.
  template <typename F>
  void ForEachKnownSlot(F&& f) const {
    size_t rank = 0;
    for (size_t w = 0; w < kBitmapWords; ++w) {
      uint64_t bits = known_[w];
      while (bits != 0) {
        const int b = std::countr_zero(bits);
        bits &= bits - 1;
        f(static_cast<uint32_t>(w * 64 + static_cast<size_t>(b)), slots_[rank++]);
      }
    }
  }
  size_t Rank(uint32_t local) const {
    size_t r = 0;
    const uint32_t w = local >> 6;
    for (uint32_t i = 0; i < w; ++i) r += static_cast<size_t>(std::popcount(known_[i]));
    const uint64_t below = (uint64_t{1} << (local & 63)) - 1;
    return r + static_cast<size_t>(std::popcount(known_[w] & below));
  }
  CellEstimate EstimateSlot(const Slot& s, const MapConfig& config) const {
    return s.is_rich() ? EstimateRich(rich_[s.rich_index()], config)
                       : EstimateCompact(s.compact, config);
  }
  void InsertNewCells(const std::array<uint64_t, kBitmapWords>& touched);
  // rich_order_ from the slots (after the codec rebuilt them).
  void RebuildRichOrder(const MapConfig& config);
  uint32_t AllocateRich(RichCell&& cell);
  void FreeRich(uint32_t index);

  BlockCoord coord_;
  mutable std::shared_mutex mutex_;
  uint64_t version_ = 0;
  uint32_t last_scan_ = 0;
  std::array<uint64_t, kBitmapWords> known_{};
  std::vector<Slot> slots_;
  std::vector<RichCell> rich_;
  std::vector<uint32_t> free_rich_;
  // Every rich cell, in local index order, with its filter key as of its last update.
  std::vector<RichEntry> rich_order_;
};

}  // namespace mapserver::mapping
