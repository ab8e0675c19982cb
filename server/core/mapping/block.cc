#include "server/core/mapping/block.h"

#include <cassert>
#include <limits>

namespace mapserver::mapping {
namespace {

bool RichCanCompact(const RichCell& r) { return r.MissOnly(); }

}  // namespace

void Block::InsertNewCells(const std::array<uint64_t, kBitmapWords>& touched) {
  std::array<uint64_t, kBitmapWords> added{};
  size_t n_added = 0;
  for (size_t w = 0; w < kBitmapWords; ++w) {
    added[w] = touched[w] & ~known_[w];
    n_added += static_cast<size_t>(std::popcount(added[w]));
  }
  if (n_added == 0) return;
  if (slots_.empty()) {  // a new block: every touched cell is new
    known_ = added;
    slots_.assign(n_added, Slot{});
    return;
  }
  std::vector<Slot> merged;
  merged.reserve(slots_.size() + n_added);
  size_t old_rank = 0;
  for (size_t w = 0; w < kBitmapWords; ++w) {
    uint64_t bits = known_[w] | added[w];
    while (bits != 0) {
      const int b = std::countr_zero(bits);
      bits &= bits - 1;
      if ((added[w] >> b) & 1u) {
        merged.push_back(Slot{});
      } else {
        merged.push_back(slots_[old_rank++]);
      }
    }
    known_[w] |= added[w];
  }
  slots_ = std::move(merged);
}

uint32_t Block::AllocateRich(RichCell&& cell) {
  if (!free_rich_.empty()) {
    const uint32_t i = free_rich_.back();
    free_rich_.pop_back();
    rich_[i] = std::move(cell);
    return i;
  }
  rich_.push_back(std::move(cell));
  return static_cast<uint32_t>(rich_.size() - 1);
}

void Block::FreeRich(uint32_t index) {
  rich_[index] = RichCell{};
  free_rich_.push_back(index);
}

uint32_t Block::Apply(const ScanBlockUpdate& update, uint32_t scan, uint64_t version,
                      const MapConfig& config) {
  InsertNewCells(update.touched);
  uint32_t breaks = 0;
  size_t word_rank = 0;
  // The first entry of rich_order_ at or after the current cell (cells come in local order).
  size_t entry = 0;
  const auto entry_at = [&](uint32_t local) {
    while (entry < rich_order_.size() && rich_order_[entry].local < local) ++entry;
    return entry;
  };
  for (size_t w = 0; w < kBitmapWords; ++w) {
    uint64_t bits = update.touched[w];
    while (bits != 0) {
      const int b = std::countr_zero(bits);
      bits &= bits - 1;
      const uint32_t local = static_cast<uint32_t>(w * 64 + static_cast<size_t>(b));
      const uint64_t below = (uint64_t{1} << b) - 1;
      Slot& slot = slots_[word_rank + static_cast<size_t>(std::popcount(known_[w] & below))];
      if (!slot.is_rich() && update.hit_slot[local] == ScanBlockUpdate::kNoHit) {
        // The common case: a ray passed through a cell that has only seen misses.
        CompactCell& c = slot.compact;
        const MissAccumulator& m = update.cells[local];
        const auto misses = static_cast<uint32_t>(m.misses);
        if (c.misses + misses <= CompactCell::kMaxCount && c.scans + 1u <= CompactCell::kMaxCount) {
          c.misses = static_cast<uint16_t>(c.misses + misses);
          c.scans = static_cast<uint16_t>(c.scans + 1);
          c.length_m += m.length_m;
        } else {
          c = CompactCell::Saturating(c.misses + static_cast<double>(misses), c.scans + 1.0,
                                      static_cast<double>(c.length_m + m.length_m));
        }
        continue;
      }
      const ScanCellUpdate u = update.CellUpdate(local);
      if (!slot.is_rich()) {
        CompactCell& c = slot.compact;
        RichCell r = RichCell::FromCompact(c, config.measurement);
        breaks += r.Push(u, scan, config) ? 1u : 0u;
        if (RichCanCompact(r)) {
          c = r.ToCompact();
        } else {
          const RichFilterKey key = FilterKeyOf(r, config);
          const uint32_t index = AllocateRich(std::move(r));
          slot = Slot::Rich(index);
          const auto at = rich_order_.begin() + static_cast<std::ptrdiff_t>(entry_at(local));
          rich_order_.insert(at, RichEntry{static_cast<uint16_t>(local), key, index});
          ++entry;
        }
        continue;
      }
      const uint32_t index = slot.rich_index();
      RichCell& r = rich_[index];
      breaks += r.Push(u, scan, config) ? 1u : 0u;
      const size_t e = entry_at(local);  // this cell's entry: rich cells have one
      assert(e < rich_order_.size() && rich_order_[e].local == local);
      if (RichCanCompact(r)) {
        const CompactCell c = r.ToCompact();
        FreeRich(index);
        slot.compact = c;
        rich_order_.erase(rich_order_.begin() + static_cast<std::ptrdiff_t>(e));
      } else {
        rich_order_[e].key = FilterKeyOf(r, config);
        ++entry;
      }
    }
    word_rank += static_cast<size_t>(std::popcount(known_[w]));
  }
  version_ = version;
  last_scan_ = scan;
  return breaks;
}

void Block::TakeStateFrom(Block& other) {
  version_ = other.version_;
  last_scan_ = other.last_scan_;
  known_ = other.known_;
  slots_ = std::move(other.slots_);
  rich_ = std::move(other.rich_);
  free_rich_ = std::move(other.free_rich_);
  rich_order_ = std::move(other.rich_order_);
  other.version_ = 0;
  other.last_scan_ = 0;
  other.known_ = {};
  other.slots_.clear();
  other.rich_.clear();
  other.free_rich_.clear();
  other.rich_order_.clear();
}

void Block::RebuildRichOrder(const MapConfig& config) {
  rich_order_.clear();
  ForEachKnownSlot([&](uint32_t local, const Slot& slot) {
    if (!slot.is_rich()) return;
    rich_order_.push_back({static_cast<uint16_t>(local), FilterKeyOf(rich_[slot.rich_index()], config), slot.rich_index()});
  });
}

size_t Block::MemoryBytes() const {
  size_t bytes = sizeof(Block) + slots_.capacity() * sizeof(Slot) +
                 rich_.capacity() * sizeof(RichCell) + free_rich_.capacity() * sizeof(uint32_t) +
                 rich_order_.capacity() * sizeof(RichEntry);
  for (const RichCell& r : rich_) bytes += r.HeapBytes();
  return bytes;
}

}  // namespace mapserver::mapping
