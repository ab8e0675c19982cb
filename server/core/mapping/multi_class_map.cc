#include "server/core/mapping/multi_class_map.h"

#include <algorithm>
#include <cmath>
#include <thread>

#include "server/core/mapping/block_codec.h"

namespace mapserver::mapping {

StatusOr<std::unique_ptr<MultiClassMap>> MultiClassMap::Create(const MapConfig& config) {
  MAPSERVER_RETURN_IF_ERROR(config.Validate());
  return std::unique_ptr<MultiClassMap>(new MultiClassMap(config));
}

void MultiClassMap::Prepare(const ScanInput& input, ScanScratch& scratch) const {
  TraceScan(config_, input, scratch);
}

void MultiClassMap::PrepareParallel(const ScanInput& input, std::span<ScanScratch> scratches) const {
  TraceScanParallel(config_, input, scratches);
}

namespace {

constexpr size_t kNotLoaded = static_cast<size_t>(-1);
// Evicted blocks read from the source at a time (ReadAhead, ForEachBlock).
constexpr size_t kLoadBatch = 64;

}  // namespace

void MultiClassMap::Account(Entry& entry, size_t bytes) const {
  if (!caching()) return;
  cache_.budget->Remove(entry.accounted_bytes);
  cache_.budget->Add(bytes);
  entry.accounted_bytes = bytes;
}

MultiClassMap::~MultiClassMap() {
  if (!caching()) return;
  for (const auto& [key, entry] : blocks_) cache_.budget->Remove(entry.accounted_bytes);
}

void MultiClassMap::EnableBlockCache(CacheOptions options) {
  std::unique_lock lock(blocks_mutex_);
  cache_ = std::move(options);
  if (!caching()) return;
  for (auto& [key, entry] : blocks_) {
    if (entry.block != nullptr) Account(entry, entry.block->MemoryBytes());
  }
}

std::shared_ptr<Block> MultiClassMap::Pin(const BlockCoord& coord) const {
  if (!BlockCoordInKeyRange(coord)) return nullptr;
  {
    // Resident, the common case of a per-block read: no vectors.
    std::shared_lock lock(blocks_mutex_);
    const auto it = blocks_.find(PackBlockKey(coord));
    if (it == blocks_.end()) return nullptr;
    if (it->second.block != nullptr) {
      it->second.last_use.store(use_clock_.fetch_add(1, std::memory_order_relaxed) + 1, std::memory_order_relaxed);
      return it->second.block;
    }
  }
  return std::move(Pin(std::span<const BlockCoord>(&coord, 1), false)[0]);
}

std::vector<std::shared_ptr<Block>> MultiClassMap::Pin(std::span<const BlockCoord> coords, bool create) const {
  std::vector<std::shared_ptr<Block>> out(coords.size());
  std::vector<size_t> pending;  // evicted or unknown
  const uint64_t now = use_clock_.fetch_add(1, std::memory_order_relaxed) + 1;
  {
    std::shared_lock lock(blocks_mutex_);
    for (size_t i = 0; i < coords.size(); ++i) {
      if (!BlockCoordInKeyRange(coords[i])) continue;
      const auto it = blocks_.find(PackBlockKey(coords[i]));
      if (it != blocks_.end() && it->second.block != nullptr) {
        out[i] = it->second.block;
        it->second.last_use.store(now, std::memory_order_relaxed);
      } else if (it != blocks_.end() || create) {
        pending.push_back(i);
      }
    }
  }
  bool added = false;
  while (!pending.empty()) {
    // The stored copies of the evicted ones, read without any lock held.
    std::vector<BlockCoord> load_coords;
    std::vector<size_t> load_of(pending.size(), kNotLoaded);
    std::vector<uint64_t> expected(pending.size(), 0);
    {
      std::shared_lock lock(blocks_mutex_);
      for (size_t k = 0; k < pending.size(); ++k) {
        const auto it = blocks_.find(PackBlockKey(coords[pending[k]]));
        if (it == blocks_.end() || it->second.block != nullptr || it->second.stored_version == 0) continue;
        load_of[k] = load_coords.size();
        expected[k] = it->second.stored_version;
        load_coords.push_back(coords[pending[k]]);
      }
    }
    std::vector<std::shared_ptr<Block>> loaded(load_coords.size());
    if (!load_coords.empty() && cache_.source != nullptr) {
      auto bytes = cache_.source->LoadBlocks(load_coords);
      if (bytes.ok() && bytes->size() == load_coords.size()) {
        for (size_t j = 0; j < load_coords.size(); ++j) {
          if (!(*bytes)[j]) continue;
          auto decoded = DecodeBlock(*(*bytes)[j], config_);
          if (decoded.ok() && (*decoded)->coord() == load_coords[j]) loaded[j] = std::move(*decoded);
        }
      }
    }
    std::vector<size_t> retry;
    std::unique_lock lock(blocks_mutex_);
    for (size_t k = 0; k < pending.size(); ++k) {
      const size_t i = pending[k];
      const BlockKey key = PackBlockKey(coords[i]);
      auto it = blocks_.find(key);
      if (it != blocks_.end() && it->second.block != nullptr) {  // made resident meanwhile
        out[i] = it->second.block;
        it->second.last_use.store(now, std::memory_order_relaxed);
        continue;
      }
      if (it == blocks_.end() && !create) continue;  // unknown
      Entry& entry = blocks_[key];
      if (entry.stored_version == 0) {
        // Unknown, or evicted before anything was stored: nothing but an empty block to read.
        entry.block = std::make_shared<Block>(coords[i]);
      } else if (load_of[k] == kNotLoaded || expected[k] != entry.stored_version) {
        retry.push_back(i);  // stored again since it was read
        continue;
      } else if (loaded[load_of[k]] == nullptr) {
        continue;  // unreadable: the caller goes without it
      } else {
        entry.block = std::move(loaded[load_of[k]]);
        block_loads_.fetch_add(1, std::memory_order_relaxed);
        maybe_evictable_ = true;
      }
      if (caching()) Account(entry, entry.block->MemoryBytes());
      entry.last_use.store(now, std::memory_order_relaxed);
      out[i] = entry.block;
      added = true;
    }
    lock.unlock();
    pending = std::move(retry);
  }
  if (added) TrimToBudget();
  return out;
}

void MultiClassMap::EvictLocked() const {
  const size_t limit = cache_.budget->limit_bytes();
  // Down to 90 %, so that a map growing at the budget's edge does not evict on every commit.
  const size_t target = limit - limit / 10;
  std::vector<std::pair<uint64_t, Entry*>> candidates;
  bool clean_pinned = false;  // evictable once its holder lets go
  for (auto& [key, entry] : blocks_) {
    if (entry.block == nullptr) continue;
    // use_count 1: nobody holds it, and nobody can pin it while the index is locked exclusive.
    if (entry.block.use_count() != 1) {
      // A block being written (lock taken) turns dirty; one that is not may be clean.
      std::shared_mutex& m = entry.block->mutex();
      if (!clean_pinned && m.try_lock_shared()) {
        clean_pinned = entry.block->version() == entry.stored_version;
        m.unlock_shared();
      }
      continue;
    }
    if (entry.block->version() != entry.stored_version) continue;  // not stored yet
    candidates.emplace_back(entry.last_use.load(std::memory_order_relaxed), &entry);
  }
  std::sort(candidates.begin(), candidates.end(),
            [](const auto& a, const auto& b) { return a.first < b.first; });
  size_t evicted = 0;
  for (const auto& [last_use, entry] : candidates) {
    if (cache_.budget->used_bytes() <= target) break;
    ++evicted;
    entry->version = entry->block->version();
    entry->known_cells = static_cast<uint32_t>(entry->block->known_cells());
    entry->rich_cells = static_cast<uint32_t>(entry->block->rich_cells());
    Account(*entry, 0);
    entry->block.reset();
    block_evictions_.fetch_add(1, std::memory_order_relaxed);
  }
  // Every clean block went and the budget still does not hold: until a block turns clean
  // (stored, loaded, restored), another pass would walk the index for nothing.
  if (evicted == candidates.size() && !clean_pinned && cache_.budget->used_bytes() > target) {
    maybe_evictable_ = false;
  }
}

void MultiClassMap::TrimToBudget() const {
  if (!caching() || !cache_.budget->over()) return;
  {
    std::unique_lock lock(blocks_mutex_);
    if (maybe_evictable_) EvictLocked();
  }
  if (cache_.budget->over() && cache_.on_pressure) cache_.on_pressure();
}

void MultiClassMap::Reaccount(std::span<const std::pair<BlockKey, size_t>> sizes) const {
  if (!caching() || sizes.empty()) return;
  {
    std::unique_lock lock(blocks_mutex_);
    for (const auto& [key, bytes] : sizes) {
      const auto it = blocks_.find(key);
      if (it != blocks_.end() && it->second.block != nullptr) Account(it->second, bytes);
    }
  }
  TrimToBudget();
}

void MultiClassMap::BlocksStored(std::span<const std::pair<BlockCoord, uint64_t>> stored) {
  std::unique_lock lock(blocks_mutex_);
  for (const auto& [coord, version] : stored) {
    if (!BlockCoordInKeyRange(coord)) continue;
    const auto it = blocks_.find(PackBlockKey(coord));
    if (it != blocks_.end()) it->second.stored_version = std::max(it->second.stored_version, version);
  }
  maybe_evictable_ = true;
}

void MultiClassMap::ReadAhead(std::span<const BlockCoord> coords, size_t i, size_t& ahead) const {
  if (!caching() || i < ahead || i >= coords.size()) return;
  ahead = std::min(i + kLoadBatch, coords.size());
  Pin(coords.subspan(i, ahead - i), false);
}

IntegrationStats MultiClassMap::Commit(const ScanScratch& scratch, int threads) {
  std::lock_guard commit_lock(commit_mutex_);
  IntegrationStats stats;
  stats.scan = scans_.load() + 1;
  stats.version = version_.load() + 1;
  stats.rays = scratch.counts();
  const size_t n = scratch.block_count();
  stats.blocks_touched = n;

  std::vector<BlockCoord> coords(n);
  for (size_t i = 0; i < n; ++i) coords[i] = scratch.CoordOfBlock(i);
  const std::vector<std::shared_ptr<Block>> targets = Pin(coords, true);
  for (size_t i = 0; i < n; ++i) {
    if (targets[i] == nullptr && BlockCoordInKeyRange(coords[i])) ++stats.blocks_unavailable;
  }
  const size_t workers = static_cast<size_t>(std::clamp(threads, 1, 64));
  const bool measure = caching();
  std::vector<size_t> cells(workers, 0), breaks(workers, 0);
  std::vector<std::vector<BlockKey>> changed(workers);
  std::vector<std::vector<std::pair<BlockKey, size_t>>> sizes(workers);  // MemoryBytes after
  const auto run = [&](size_t w) {
    for (size_t i = w; i < n; i += workers) {
      if (targets[i] == nullptr) continue;
      const ScanBlockUpdate update = scratch.UpdateOfBlock(i);
      std::unique_lock block_lock(targets[i]->mutex());
      // A restored block that already holds this scan (recovery replay; see the header).
      if (targets[i]->version() >= stats.version) continue;
      breaks[w] += targets[i]->Apply(update, stats.scan, stats.version, config_);
      cells[w] += update.CountTouched();
      const BlockKey key = PackBlockKey(targets[i]->coord());
      changed[w].push_back(key);
      if (measure) sizes[w].emplace_back(key, targets[i]->MemoryBytes());
    }
  };
  std::vector<std::thread> pool;
  for (size_t w = 1; w < workers; ++w) pool.emplace_back(run, w);
  run(0);
  for (auto& t : pool) t.join();
  for (size_t w = 0; w < workers; ++w) {
    stats.cells_touched += cells[w];
    stats.cells_with_breaks += breaks[w];
  }
  {
    std::lock_guard dirty_lock(dirty_mutex_);
    for (const auto& keys : changed) dirty_.insert(keys.begin(), keys.end());
  }
  scans_.store(stats.scan);
  version_.store(stats.version);
  for (size_t w = 1; w < workers; ++w) sizes[0].insert(sizes[0].end(), sizes[w].begin(), sizes[w].end());
  Reaccount(sizes[0]);
  return stats;
}

IntegrationStats MultiClassMap::Integrate(const ScanInput& input, int threads) {
  std::lock_guard lock(integrate_mutex_);
  const size_t t = static_cast<size_t>(std::clamp(threads, 1, 64));
  if (own_scratch_.size() < t) own_scratch_ = std::vector<ScanScratch>(t);
  if (t == 1) {
    Prepare(input, own_scratch_[0]);
  } else {
    PrepareParallel(input, std::span<ScanScratch>(own_scratch_.data(), t));
  }
  return Commit(own_scratch_[0], threads);
}

Eigen::Vector3f MultiClassMap::CellCenter(const CellIndex& c) const {
  const double s = config_.voxel_size_m;
  return Eigen::Vector3f(static_cast<float>((c.x + 0.5) * s), static_cast<float>((c.y + 0.5) * s),
                         static_cast<float>((c.z + 0.5) * s));
}

CellIndex MultiClassMap::CellOfPoint(const Eigen::Vector3d& p_map) const {
  return geometry::CellOf(p_map, 1.0 / config_.voxel_size_m);
}

std::vector<BlockCoord> MultiClassMap::BlocksOverlapping(const CellIndex& lo, const CellIndex& hi) const {
  const BlockCoord blo = BlockOfCell(lo), bhi = BlockOfCell(hi);
  std::vector<BlockCoord> out;
  std::shared_lock lock(blocks_mutex_);
  const double span = (static_cast<double>(bhi.x) - blo.x + 1) * (static_cast<double>(bhi.y) - blo.y + 1) *
                      (static_cast<double>(bhi.z) - blo.z + 1);
  if (span < static_cast<double>(blocks_.size())) {
    for (int32_t z = blo.z; z <= bhi.z; ++z)
      for (int32_t y = blo.y; y <= bhi.y; ++y)
        for (int32_t x = blo.x; x <= bhi.x; ++x) {
          if (blocks_.count(PackBlockKey({x, y, z})) != 0) out.push_back({x, y, z});
        }
  } else {
    for (const auto& [key, entry] : blocks_) {
      const BlockCoord c = UnpackBlockKey(key);
      if (c.x >= blo.x && c.x <= bhi.x && c.y >= blo.y && c.y <= bhi.y && c.z >= blo.z && c.z <= bhi.z) {
        out.push_back(c);
      }
    }
  }
  return out;
}

void MultiClassMap::ReadBlockCells(const BlockCoord& bc, const CellIndex& lo, const CellIndex& hi,
                                   const RegionFilter& filter, const std::function<void(const CellReading&)>& f) const {
  const std::shared_ptr<const Block> b = Pin(bc);
  if (b == nullptr) return;
  const auto passes = [&](const RichFilterKey& key) {
    return KeyPassesFilter(key, filter.min_reflectance, filter.type_mask);
  };
  // Every compact (miss-only) cell has the same reflectance and most likely type, whatever its
  // counts (EstimateCompact; asserted in multi_class_map_test), so one probe decides for all.
  const CellEstimate compact = EstimateCompact(CompactCell{}, config_);
  const bool with_compact = !filter.hits_only && passes({compact.reflectance, compact.most_likely});
  const CellIndex first = CellOfLocal(bc, 0);
  const CellIndex last = CellOfLocal(bc, kBlockCells - 1);
  const bool inside =
      first.x >= lo.x && first.y >= lo.y && first.z >= lo.z && last.x <= hi.x && last.y <= hi.y && last.z <= hi.z;
  const auto accept = [&](uint32_t local) {
    if (inside) return true;
    const CellIndex c = CellOfLocal(bc, local);
    return c.x >= lo.x && c.x <= hi.x && c.y >= lo.y && c.y <= hi.y && c.z >= lo.z && c.z <= hi.z;
  };
  // Every cell given to emit passed the filter: compact ones all do when with_compact, rich ones
  // by their key or RichPassesFilter (the values of their estimate, by the same code).
  const auto emit = [&](uint32_t local, const CellEstimate& e) {
    const CellIndex c = CellOfLocal(bc, local);
    f({c, CellCenter(c), e});
  };
  std::shared_lock lock(b->mutex());
  if (!with_compact) {
    // Rich cells only (nearly every filtered read: most cells of a LiDAR map are compact).
    b->ForEachRichCellIf(config_, accept, passes, emit);
    return;
  }
  b->ForEachCellIf(
      config_, accept, [&](const RichCell& r) { return RichPassesFilter(r, config_, filter.min_reflectance, filter.type_mask); },
      emit);
}

std::vector<CellReading> MultiClassMap::ReadRegion(const Eigen::AlignedBox3d& box_map,
                                                   const RegionFilter& filter) const {
  std::vector<CellReading> out;
  if (box_map.isEmpty()) return out;
  const CellIndex lo = CellOfPoint(box_map.min());
  const CellIndex hi = CellOfPoint(box_map.max());
  const std::vector<BlockCoord> coords = BlocksOverlapping(lo, hi);
  size_t ahead = 0;
  for (size_t i = 0; i < coords.size(); ++i) {
    ReadAhead(coords, i, ahead);
    ReadBlockCells(coords[i], lo, hi, filter, [&](const CellReading& r) { out.push_back(r); });
  }
  return out;
}

std::optional<CellEstimate> MultiClassMap::ReadCell(const CellIndex& cell) const {
  const std::shared_ptr<const Block> b = Pin(BlockOfCell(cell));
  if (b == nullptr) return std::nullopt;
  std::shared_lock lock(b->mutex());
  const uint32_t local = LocalIndex(cell);
  if (!b->Knows(local)) return std::nullopt;
  return b->Estimate(local, config_);
}

void MultiClassMap::ReadCells(std::span<const CellIndex> cells, std::span<std::optional<CellEstimate>> out) const {
  // Cells in block order, so that each block is pinned and locked once.
  std::vector<std::pair<BlockKey, uint32_t>> order;
  order.reserve(cells.size());
  for (size_t i = 0; i < cells.size(); ++i) {
    out[i].reset();
    const BlockCoord b = BlockOfCell(cells[i]);
    if (BlockCoordInKeyRange(b)) order.emplace_back(PackBlockKey(b), static_cast<uint32_t>(i));
  }
  std::sort(order.begin(), order.end());
  std::vector<BlockCoord> coords;
  for (size_t i = 0; i < order.size(); ++i) {
    if (i == 0 || order[i].first != order[i - 1].first) coords.push_back(UnpackBlockKey(order[i].first));
  }
  const std::vector<std::shared_ptr<Block>> blocks = Pin(coords, false);
  size_t next = 0;
  for (size_t b = 0; b < coords.size(); ++b) {
    const BlockKey key = PackBlockKey(coords[b]);
    size_t end = next;
    while (end < order.size() && order[end].first == key) ++end;
    if (blocks[b] != nullptr) {
      std::shared_lock lock(blocks[b]->mutex());
      for (size_t k = next; k < end; ++k) {
        const uint32_t local = LocalIndex(cells[order[k].second]);
        if (blocks[b]->Knows(local)) out[order[k].second] = blocks[b]->Estimate(local, config_);
      }
    }
    next = end;
  }
}

Status MultiClassMap::ForEachBlock(const std::function<void(const Block&)>& f) const {
  std::vector<std::shared_ptr<const Block>> resident;
  std::vector<BlockCoord> evicted;
  {
    std::shared_lock lock(blocks_mutex_);
    resident.reserve(blocks_.size());
    for (const auto& [key, entry] : blocks_) {
      if (entry.block != nullptr) {
        resident.push_back(entry.block);
      } else if (entry.stored_version != 0) {
        evicted.push_back(UnpackBlockKey(key));
      }
    }
  }
  for (const auto& b : resident) {
    std::shared_lock lock(b->mutex());
    f(*b);
  }
  // Evicted blocks are read from their stored copy, which is current (only clean blocks are
  // evicted), without making them resident: a whole-map read must not flush the cache.
  for (size_t i = 0; i < evicted.size(); i += kLoadBatch) {
    const auto batch = std::span<const BlockCoord>(evicted).subspan(i, std::min(kLoadBatch, evicted.size() - i));
    auto bytes = cache_.source->LoadBlocks(batch);
    if (!bytes.ok()) return bytes.status();
    for (size_t j = 0; j < batch.size(); ++j) {
      if (!(*bytes)[j]) continue;  // deleted since
      auto decoded = DecodeBlock(*(*bytes)[j], config_);
      if (!decoded.ok()) return decoded.status();
      block_loads_.fetch_add(1, std::memory_order_relaxed);
      f(**decoded);
    }
  }
  return Status::Ok();
}

DirtyKeys MultiClassMap::TakeDirtyKeys() {
  DirtyKeys dirty;
  std::unordered_set<BlockKey> keys;
  {
    // Between commits: the counters and the dirty marks are of the same scans.
    std::lock_guard commit_lock(commit_mutex_);
    dirty.scans = scans_.load();
    dirty.version = version_.load();
    std::lock_guard dirty_lock(dirty_mutex_);
    keys.swap(dirty_);
  }
  dirty.coords.reserve(keys.size());
  for (BlockKey key : keys) dirty.coords.push_back(UnpackBlockKey(key));
  return dirty;
}

std::vector<DirtyBlock> MultiClassMap::EncodeBlocks(std::span<const BlockCoord> coords) const {
  std::vector<DirtyBlock> out;
  out.reserve(coords.size());
  // Dirty blocks are resident (their version is not the stored one, so they are not evicted).
  for (const std::shared_ptr<Block>& b : Pin(coords, false)) {
    if (b == nullptr) continue;
    std::shared_lock lock(b->mutex());
    out.push_back({b->coord(), EncodeBlock(*b), b->version(), b->last_scan()});
  }
  return out;
}

DirtySnapshot MultiClassMap::TakeDirtyBlocks() {
  DirtyKeys dirty = TakeDirtyKeys();
  return {dirty.scans, dirty.version, EncodeBlocks(dirty.coords)};
}

void MultiClassMap::MarkDirty(std::span<const BlockCoord> coords) {
  std::lock_guard dirty_lock(dirty_mutex_);
  for (const BlockCoord& c : coords) {
    if (BlockCoordInKeyRange(c)) dirty_.insert(PackBlockKey(c));
  }
}

Status MultiClassMap::RestoreBlock(const BlockCoord& coord, std::string_view encoded) {
  if (!BlockCoordInKeyRange(coord)) {
    return InvalidArgumentError("RestoreBlock: block (" + std::to_string(coord.x) + ", " +
                                std::to_string(coord.y) + ", " + std::to_string(coord.z) +
                                ") is outside the key range");
  }
  StatusOr<std::unique_ptr<Block>> decoded = DecodeBlock(encoded, config_);
  if (!decoded.ok()) return decoded.status();
  if (!((*decoded)->coord() == coord)) {
    return DataLossError("RestoreBlock: bytes of block (" + std::to_string((*decoded)->coord().x) +
                         ", " + std::to_string((*decoded)->coord().y) + ", " +
                         std::to_string((*decoded)->coord().z) + ") given for block (" +
                         std::to_string(coord.x) + ", " + std::to_string(coord.y) + ", " +
                         std::to_string(coord.z) + ")");
  }
  {
    std::unique_lock lock(blocks_mutex_);
    Entry& entry = blocks_[PackBlockKey(coord)];
    if (entry.block == nullptr) {
      entry.block = std::move(*decoded);
    } else {
      std::unique_lock block_lock(entry.block->mutex());
      entry.block->TakeStateFrom(**decoded);
    }
    entry.stored_version = entry.block->version();
    maybe_evictable_ = true;
    if (caching()) Account(entry, entry.block->MemoryBytes());
  }
  TrimToBudget();
  return Status::Ok();
}

void MultiClassMap::RestoreCounters(uint32_t scans, uint64_t version) {
  std::lock_guard commit_lock(commit_mutex_);
  scans_.store(scans);
  version_.store(version);
}

std::optional<uint64_t> MultiClassMap::BlockVersion(const BlockCoord& coord) const {
  if (!BlockCoordInKeyRange(coord)) return std::nullopt;
  std::shared_lock lock(blocks_mutex_);
  const auto it = blocks_.find(PackBlockKey(coord));
  if (it == blocks_.end()) return std::nullopt;
  if (it->second.block == nullptr) return it->second.version;
  std::shared_lock block_lock(it->second.block->mutex());
  return it->second.block->version();
}

std::vector<std::pair<BlockCoord, uint64_t>> MultiClassMap::BlocksChangedSince(
    uint64_t since_version) const {
  std::vector<std::pair<BlockCoord, uint64_t>> out;
  {
    // From the index: evicted blocks keep their versions there.
    std::shared_lock lock(blocks_mutex_);
    for (const auto& [key, entry] : blocks_) {
      uint64_t version = entry.version;
      if (entry.block != nullptr) {
        std::shared_lock block_lock(entry.block->mutex());
        version = entry.block->version();
      }
      if (version > since_version) out.emplace_back(UnpackBlockKey(key), version);
    }
  }
  std::sort(out.begin(), out.end(), [](const auto& a, const auto& b) {
    return a.second != b.second ? a.second < b.second : PackBlockKey(a.first) < PackBlockKey(b.first);
  });
  return out;
}

MapStats MultiClassMap::Stats() const {
  MapStats s;
  std::shared_lock lock(blocks_mutex_);
  s.blocks = blocks_.size();
  // Index: buckets plus one node (key, entry, next, cached hash) per block.
  s.memory_bytes = sizeof(*this) + blocks_.bucket_count() * sizeof(void*) +
                   blocks_.size() * (sizeof(BlockKey) + sizeof(Entry) + 2 * sizeof(void*));
  for (const auto& [key, entry] : blocks_) {
    if (entry.block == nullptr) {
      s.known_cells += entry.known_cells;
      s.rich_cells += entry.rich_cells;
      continue;
    }
    ++s.resident_blocks;
    std::shared_lock block_lock(entry.block->mutex());
    s.known_cells += entry.block->known_cells();
    s.rich_cells += entry.block->rich_cells();
    s.memory_bytes += entry.block->MemoryBytes();
  }
  s.scans = scans_.load();
  s.version = version_.load();
  s.block_loads = block_loads_.load();
  s.block_evictions = block_evictions_.load();
  return s;
}

}  // namespace mapserver::mapping
