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

Block* MultiClassMap::GetOrCreateBlock(const BlockCoord& b) {
  const BlockKey key = PackBlockKey(b);
  {
    std::shared_lock lock(blocks_mutex_);
    auto it = blocks_.find(key);
    if (it != blocks_.end()) return it->second.get();
  }
  std::unique_lock lock(blocks_mutex_);
  auto& slot = blocks_[key];
  if (!slot) slot = std::make_unique<Block>(b);
  return slot.get();
}

const Block* MultiClassMap::FindBlock(const BlockCoord& b) const {
  std::shared_lock lock(blocks_mutex_);
  auto it = blocks_.find(PackBlockKey(b));
  return it == blocks_.end() ? nullptr : it->second.get();
}

IntegrationStats MultiClassMap::Commit(const ScanScratch& scratch, int threads) {
  std::lock_guard commit_lock(commit_mutex_);
  IntegrationStats stats;
  stats.scan = scans_.load() + 1;
  stats.version = version_.load() + 1;
  stats.rays = scratch.counts();
  const size_t n = scratch.block_count();
  stats.blocks_touched = n;

  std::vector<Block*> targets(n);
  for (size_t i = 0; i < n; ++i) {
    const BlockCoord c = scratch.CoordOfBlock(i);
    targets[i] = BlockCoordInKeyRange(c) ? GetOrCreateBlock(c) : nullptr;
  }
  const size_t workers = static_cast<size_t>(std::clamp(threads, 1, 64));
  std::vector<size_t> cells(workers, 0), breaks(workers, 0);
  std::vector<std::vector<BlockKey>> changed(workers);
  const auto run = [&](size_t w) {
    for (size_t i = w; i < n; i += workers) {
      if (targets[i] == nullptr) continue;
      const ScanBlockUpdate update = scratch.UpdateOfBlock(i);
      std::unique_lock block_lock(targets[i]->mutex());
      // A restored block that already holds this scan (recovery replay; see the header).
      if (targets[i]->version() >= stats.version) continue;
      breaks[w] += targets[i]->Apply(update, stats.scan, stats.version, config_);
      cells[w] += update.CountTouched();
      changed[w].push_back(PackBlockKey(targets[i]->coord()));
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
    for (const auto& [key, block] : blocks_) {
      const BlockCoord c = block->coord();
      if (c.x >= blo.x && c.x <= bhi.x && c.y >= blo.y && c.y <= bhi.y && c.z >= blo.z && c.z <= bhi.z) {
        out.push_back(c);
      }
    }
  }
  return out;
}

void MultiClassMap::ReadBlockCells(const BlockCoord& bc, const CellIndex& lo, const CellIndex& hi,
                                   const RegionFilter& filter, const std::function<void(const CellReading&)>& f) const {
  const Block* b = FindBlock(bc);
  if (b == nullptr) return;
  const auto passes = [&](const CellEstimate& e) {
    return e.reflectance >= filter.min_reflectance && ((filter.type_mask >> static_cast<int>(e.most_likely)) & 1u) != 0;
  };
  // Every compact (miss-only) cell has the same reflectance and most likely type, whatever its
  // counts (EstimateCompact; asserted in multi_class_map_test), so one probe decides for all.
  const bool with_compact = !filter.hits_only && passes(EstimateCompact(CompactCell{}, config_));
  const CellIndex first = CellOfLocal(bc, 0);
  const CellIndex last = CellOfLocal(bc, kBlockCells - 1);
  const bool inside =
      first.x >= lo.x && first.y >= lo.y && first.z >= lo.z && last.x <= hi.x && last.y <= hi.y && last.z <= hi.z;
  std::shared_lock lock(b->mutex());
  b->ForEachCellIf(
      config_, with_compact,
      [&](uint32_t local) {
        if (inside) return true;
        const CellIndex c = CellOfLocal(bc, local);
        return c.x >= lo.x && c.x <= hi.x && c.y >= lo.y && c.y <= hi.y && c.z >= lo.z && c.z <= hi.z;
      },
      [&](const RichCell& r) { return RichPassesFilter(r, config_, filter.min_reflectance, filter.type_mask); },
      [&](uint32_t local, const CellEstimate& e) {
        if (!passes(e)) return;
        const CellIndex c = CellOfLocal(bc, local);
        f({c, CellCenter(c), e});
      });
}

std::vector<CellReading> MultiClassMap::ReadRegion(const Eigen::AlignedBox3d& box_map,
                                                   const RegionFilter& filter) const {
  std::vector<CellReading> out;
  if (box_map.isEmpty()) return out;
  const CellIndex lo = CellOfPoint(box_map.min());
  const CellIndex hi = CellOfPoint(box_map.max());
  for (const BlockCoord& coord : BlocksOverlapping(lo, hi)) {
    ReadBlockCells(coord, lo, hi, filter, [&](const CellReading& r) { out.push_back(r); });
  }
  return out;
}

std::optional<CellEstimate> MultiClassMap::ReadCell(const CellIndex& cell) const {
  const Block* b = FindBlock(BlockOfCell(cell));
  if (b == nullptr) return std::nullopt;
  std::shared_lock lock(b->mutex());
  const uint32_t local = LocalIndex(cell);
  if (!b->Knows(local)) return std::nullopt;
  return b->Estimate(local, config_);
}

void MultiClassMap::ForEachBlock(const std::function<void(const Block&)>& f) const {
  std::vector<const Block*> all;
  {
    std::shared_lock lock(blocks_mutex_);
    all.reserve(blocks_.size());
    for (const auto& [key, block] : blocks_) all.push_back(block.get());
  }
  for (const Block* b : all) {
    std::shared_lock lock(b->mutex());
    f(*b);
  }
}

DirtySnapshot MultiClassMap::TakeDirtyBlocks() {
  DirtySnapshot snap;
  std::unordered_set<BlockKey> keys;
  {
    // Between commits: the counters and the dirty marks are of the same scans.
    std::lock_guard commit_lock(commit_mutex_);
    snap.scans = scans_.load();
    snap.version = version_.load();
    std::lock_guard dirty_lock(dirty_mutex_);
    keys.swap(dirty_);
  }
  snap.blocks.reserve(keys.size());
  for (BlockKey key : keys) {
    const Block* b = FindBlock(UnpackBlockKey(key));
    if (b == nullptr) continue;
    std::shared_lock lock(b->mutex());
    snap.blocks.push_back({b->coord(), EncodeBlock(*b), b->version(), b->last_scan()});
  }
  return snap;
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
  Block* target = GetOrCreateBlock(coord);
  std::unique_lock lock(target->mutex());
  target->TakeStateFrom(**decoded);
  return Status::Ok();
}

void MultiClassMap::RestoreCounters(uint32_t scans, uint64_t version) {
  std::lock_guard commit_lock(commit_mutex_);
  scans_.store(scans);
  version_.store(version);
}

std::optional<uint64_t> MultiClassMap::BlockVersion(const BlockCoord& coord) const {
  if (!BlockCoordInKeyRange(coord)) return std::nullopt;
  const Block* b = FindBlock(coord);
  if (b == nullptr) return std::nullopt;
  std::shared_lock lock(b->mutex());
  return b->version();
}

std::vector<std::pair<BlockCoord, uint64_t>> MultiClassMap::BlocksChangedSince(
    uint64_t since_version) const {
  std::vector<std::pair<BlockCoord, uint64_t>> out;
  ForEachBlock([&](const Block& b) {
    if (b.version() > since_version) out.emplace_back(b.coord(), b.version());
  });
  std::sort(out.begin(), out.end(), [](const auto& a, const auto& b) {
    return a.second != b.second ? a.second < b.second : PackBlockKey(a.first) < PackBlockKey(b.first);
  });
  return out;
}

MapStats MultiClassMap::Stats() const {
  MapStats s;
  std::shared_lock lock(blocks_mutex_);
  s.blocks = blocks_.size();
  // Index: buckets plus one node (key, pointer, next, cached hash) per block.
  s.memory_bytes = sizeof(*this) + blocks_.bucket_count() * sizeof(void*) +
                   blocks_.size() * (sizeof(BlockKey) + 3 * sizeof(void*));
  for (const auto& [key, block] : blocks_) {
    std::shared_lock block_lock(block->mutex());
    s.known_cells += block->known_cells();
    s.rich_cells += block->rich_cells();
    s.memory_bytes += block->MemoryBytes();
  }
  s.scans = scans_.load();
  s.version = version_.load();
  return s;
}

}  // namespace mapserver::mapping
