// The persistent 3D multi-class grid map of one map id (thesis ch. 6, 7; DESIGN §4-5):
// sparse hashed blocks of cells in the map frame (ENU), each cell with reflectance, a histogram
// over {static, movable, moving, miss} and per-cell break points.
//
// Thread-safety: all methods are safe to call concurrently. Scans are traced without any lock
// (Prepare), and committed one at a time in the order Commit is entered, so concurrent
// integration gives the map of integrating the scans sequentially in commit order. A commit
// holds each block's lock only while that block is updated; readers take block locks shared,
// so they never see a half-updated cell and never hold up a writer for more than one block.
//
// Bounded memory (EnableBlockCache): the map then keeps an index of every block it has (its
// version and cell counts), but only some blocks resident, within a byte budget shared by the
// maps of a node. A block that is not resident is read from its BlockSource (the stored map)
// when a commit or a read needs it. Only clean blocks are evicted (those whose version is the
// one stored: see BlocksStored), least recently used first, and never while a reader or a commit
// holds them; when the budget is exceeded and nothing can be evicted, the map asks for a flush
// (CacheOptions::on_pressure). Answers are the same whether the blocks were resident or not.
#pragma once

#include <Eigen/Geometry>
#include <atomic>
#include <functional>
#include <memory>
#include <mutex>
#include <optional>
#include <shared_mutex>
#include <span>
#include <string>
#include <string_view>
#include <unordered_map>
#include <unordered_set>
#include <vector>

#include "server/core/mapping/block.h"
#include "server/core/mapping/map_config.h"
#include "server/core/mapping/scan_scratch.h"
#include "common/status.h"

namespace mapserver::mapping {

struct IntegrationStats {
  uint32_t scan = 0;  // index this scan got in the map (1-based)
  uint64_t version = 0;
  TraceCounts rays;
  size_t blocks_touched = 0;
  size_t cells_touched = 0;
  size_t cells_with_breaks = 0;
  // Blocks the scan could not be applied to: stored but not readable (BlockSource error). The
  // stored block is left as it is (never replaced by an empty one).
  size_t blocks_unavailable = 0;
};

struct CellReading {
  CellIndex cell;
  Eigen::Vector3f center_m;  // map frame
  CellEstimate estimate;
};

struct RegionFilter {
  float min_reflectance = 0.5f;
  // Bit i set: keep cells whose most likely type is DynamicType(i).
  uint8_t type_mask = 0b111;
  // Only cells with hit evidence since their last break point (rich cells): a cell that rays
  // only passed through has no dynamic type to speak of, whatever its (uniform) histogram's
  // most likely entry is. Set whenever a caller filters by type.
  bool hits_only = false;
};

struct MapStats {
  size_t blocks = 0;
  size_t known_cells = 0;
  size_t rich_cells = 0;
  size_t memory_bytes = 0;  // everything the map holds in memory (resident blocks, index)
  uint32_t scans = 0;
  uint64_t version = 0;
  // With a block cache (EnableBlockCache); otherwise every block is resident.
  size_t resident_blocks = 0;
  uint64_t block_loads = 0;      // blocks read from the BlockSource
  uint64_t block_evictions = 0;  // blocks dropped from memory (their stored copy is current)
};

// Where a map with bounded memory reads the blocks it does not hold: the stored map.
// Thread-safety: called from any thread, concurrently.
class BlockSource {
 public:
  virtual ~BlockSource() = default;
  // The stored bytes (EncodeBlock) of each of `coords`, in order; nullopt for a block never
  // stored.
  virtual StatusOr<std::vector<std::optional<std::string>>> LoadBlocks(std::span<const BlockCoord> coords) = 0;
};

// A byte budget for the resident blocks of the maps that share it (one per node).
class MemoryBudget {
 public:
  explicit MemoryBudget(size_t limit_bytes) : limit_bytes_(limit_bytes) {}
  size_t limit_bytes() const { return limit_bytes_; }
  size_t used_bytes() const { return used_bytes_.load(std::memory_order_relaxed); }
  bool over() const { return used_bytes() > limit_bytes_; }
  void Add(size_t bytes) { used_bytes_.fetch_add(bytes, std::memory_order_relaxed); }
  void Remove(size_t bytes) { used_bytes_.fetch_sub(bytes, std::memory_order_relaxed); }

 private:
  const size_t limit_bytes_;
  std::atomic<size_t> used_bytes_{0};
};

struct CacheOptions {
  std::unique_ptr<BlockSource> source;
  std::shared_ptr<MemoryBudget> budget;
  // Called (from the thread that found it) when the budget is exceeded and only blocks not yet
  // stored could be evicted: a flush makes them evictable. Must be short and must not call into
  // the map.
  std::function<void()> on_pressure;
};

// A block changed since the previous TakeDirtyBlocks, encoded for storage (block_codec.h).
struct DirtyBlock {
  BlockCoord coord;
  std::string encoded;    // EncodeBlock bytes
  uint64_t version = 0;   // map version of the block's last change (also inside `encoded`)
  uint32_t last_scan = 0; // scan index of the block's last change
};

// What TakeDirtyBlocks hands to a flusher. Every change of scans 1..`scans` is in `blocks` or in
// blocks taken earlier; a block may also hold changes of later scans (its `version` says so,
// and replay skips them: see Commit).
struct DirtySnapshot {
  uint32_t scans = 0;
  uint64_t version = 0;
  std::vector<DirtyBlock> blocks;
};

// The same before encoding (TakeDirtyKeys): a flusher that writes a large snapshot in parts
// encodes one part at a time (EncodeBlocks), so that it never holds all of them encoded.
struct DirtyKeys {
  uint32_t scans = 0;
  uint64_t version = 0;
  std::vector<BlockCoord> coords;
};

class MultiClassMap {
 public:
  static StatusOr<std::unique_ptr<MultiClassMap>> Create(const MapConfig& config);
  // Gives the resident blocks' bytes back to the budget.
  ~MultiClassMap();
  MultiClassMap(const MultiClassMap&) = delete;
  MultiClassMap& operator=(const MultiClassMap&) = delete;

  const MapConfig& config() const { return config_; }

  // Traces a scan into `scratch` (one per thread; reused across scans). Reads nothing of the map.
  void Prepare(const ScanInput& input, ScanScratch& scratch) const;
  // Prepare on scratches.size() threads; the result is in scratches[0].
  void PrepareParallel(const ScanInput& input, std::span<ScanScratch> scratches) const;
  // Applies a prepared scan; the commit uses `threads` threads on disjoint blocks.
  IntegrationStats Commit(const ScanScratch& scratch, int threads = 1);
  // Prepare + Commit with scratch owned by the map (serialised with other Integrate calls).
  IntegrationStats Integrate(const ScanInput& input, int threads = 1);

  // Known cells inside `box_map` passing `filter`, in block order.
  std::vector<CellReading> ReadRegion(const Eigen::AlignedBox3d& box_map,
                                      const RegionFilter& filter) const;
  // The coordinates of the allocated blocks that hold cells of [lo, hi] (both included), in
  // unspecified order.
  std::vector<BlockCoord> BlocksOverlapping(const CellIndex& lo, const CellIndex& hi) const;
  // Calls f(reading) for the known cells of block `coord` inside [lo, hi] passing `filter`, in
  // the block's (z, y, x) order, under the block's shared lock (f must not call into the map).
  void ReadBlockCells(const BlockCoord& coord, const CellIndex& lo, const CellIndex& hi, const RegionFilter& filter,
                      const std::function<void(const CellReading&)>& f) const;
  std::optional<CellEstimate> ReadCell(const CellIndex& cell) const;
  // ReadCell of each of `cells` into out[i] (out.size() == cells.size()), one pin and one shared
  // lock per block of the batch: what a per-point lookup of a whole scan needs.
  void ReadCells(std::span<const CellIndex> cells, std::span<std::optional<CellEstimate>> out) const;
  // Calls f(block) for every block under the block's shared lock, in unspecified order; an
  // evicted block is read from the source for the call (and not made resident). Errors: the
  // source's, DATA_LOSS for a stored block that does not decode (f has seen the blocks before).
  Status ForEachBlock(const std::function<void(const Block&)>& f) const;
  // For a reader going through `coords` in order, block by block: call before it reads
  // coords[i]. Once per batch of 64 (`ahead` is the reader's mark, 0 at the start), reads the
  // blocks of the batch that are not resident in one storage read, so that the per-block reads
  // do not each wait for storage. No-op without a block cache.
  void ReadAhead(std::span<const BlockCoord> coords, size_t i, size_t& ahead) const;
  Eigen::Vector3f CellCenter(const CellIndex& c) const;
  CellIndex CellOfPoint(const Eigen::Vector3d& p_map) const;

  // --- Persistence and recovery (storage/, DESIGN §7) ---
  //
  // Dirty tracking: each commit marks the blocks it changed. TakeDirtyBlocks returns them
  // encoded, with the map counters as of the moment they were taken, and clears the marks.
  // A flusher that fails to store them gives them back with MarkDirty.
  //
  // Recovery: RestoreBlock for every stored block, RestoreCounters with the counters stored
  // with the last flush, then integrate the logged frames after that flush in log order.
  // A block restored with a version >= a replayed scan's version already holds that scan, and
  // Commit leaves it alone (in normal operation a block's version is always below the new
  // scan's, so this rule never fires), which makes replay apply each frame to each block
  // exactly once.

  DirtySnapshot TakeDirtyBlocks();
  // TakeDirtyBlocks in two steps: the counters and the dirty blocks' coordinates (the marks are
  // cleared), then the blocks' encodings, a part at a time (a block not known is left out).
  DirtyKeys TakeDirtyKeys();
  std::vector<DirtyBlock> EncodeBlocks(std::span<const BlockCoord> coords) const;
  void MarkDirty(std::span<const BlockCoord> coords);
  // Replaces (or creates) the block at `coord` by the decoded `encoded`; the block is not
  // marked dirty. Errors: DATA_LOSS from DecodeBlock, or when the bytes are of another block;
  // INVALID_ARGUMENT for coordinates outside the key range.
  Status RestoreBlock(const BlockCoord& coord, std::string_view encoded);
  // Sets the scan count and map version (the next commit gets scans + 1, version + 1).
  void RestoreCounters(uint32_t scans, uint64_t version);
  // Map version of the block's last change; nullopt for an unknown block.
  std::optional<uint64_t> BlockVersion(const BlockCoord& coord) const;

  // --- Bounded memory ---
  // Turns on the block cache (before the map is used): blocks are then evicted to keep
  // `options.budget` and read back from `options.source`.
  void EnableBlockCache(CacheOptions options);
  // These blocks were stored at these versions (a flush's successful write): a block whose
  // version is still the stored one may be evicted.
  void BlocksStored(std::span<const std::pair<BlockCoord, uint64_t>> stored);
  // Evicts clean blocks, least recently used first, until the shared budget holds (or nothing
  // evictable is left). Called by the map itself after commits and loads; by the runtime after
  // a flush.
  void TrimToBudget() const;
  // Blocks whose version is greater than `since_version`, with their versions, ascending by
  // version (a change stream's catch-up).
  std::vector<std::pair<BlockCoord, uint64_t>> BlocksChangedSince(uint64_t since_version) const;

  MapStats Stats() const;
  uint32_t scan_count() const { return scans_.load(); }
  uint64_t version() const { return version_.load(); }

 private:
  explicit MultiClassMap(const MapConfig& config) : config_(config) {}

  // One block of the index: resident (`block` set) or evicted (its counters kept here).
  struct Entry {
    std::shared_ptr<Block> block;
    uint64_t stored_version = 0;  // version of the stored copy (0: never stored)
    size_t accounted_bytes = 0;   // what the budget counts for it while resident
    mutable std::atomic<uint64_t> last_use{0};
    // While evicted: the block's state as of its eviction.
    uint64_t version = 0;
    uint32_t known_cells = 0;
    uint32_t rich_cells = 0;
  };

  // The blocks of `coords`, resident afterwards and held by the caller; read from the source
  // when evicted; created empty when unknown and `create`. Null for an unknown block without
  // `create`, for coordinates outside the key range and for a block the source cannot read.
  std::vector<std::shared_ptr<Block>> Pin(std::span<const BlockCoord> coords, bool create) const;
  std::shared_ptr<Block> Pin(const BlockCoord& coord) const;
  // Budget bookkeeping of resident blocks whose size changed; then TrimToBudget.
  void Reaccount(std::span<const std::pair<BlockKey, size_t>> sizes) const;
  // Counts `bytes` for the entry instead of what it counted (blocks_mutex_ held exclusive).
  void Account(Entry& entry, size_t bytes) const;
  void EvictLocked() const;  // blocks_mutex_ held exclusive
  bool caching() const { return cache_.budget != nullptr; }

  const MapConfig config_;
  std::mutex commit_mutex_;     // serialises commits (scan order)
  std::mutex integrate_mutex_;  // guards own_scratch_
  std::vector<ScanScratch> own_scratch_;
  mutable std::shared_mutex blocks_mutex_;  // guards the block index (not the blocks' cells)
  mutable std::unordered_map<BlockKey, Entry> blocks_;
  CacheOptions cache_;  // set once, before use
  mutable std::atomic<uint64_t> use_clock_{0};
  // False after an eviction pass found nothing more to evict; guarded by blocks_mutex_.
  mutable bool maybe_evictable_ = true;
  mutable std::atomic<uint64_t> block_loads_{0};
  mutable std::atomic<uint64_t> block_evictions_{0};
  std::mutex dirty_mutex_;
  std::unordered_set<BlockKey> dirty_;  // guarded by dirty_mutex_
  std::atomic<uint32_t> scans_{0};
  std::atomic<uint64_t> version_{0};
};

}  // namespace mapserver::mapping
