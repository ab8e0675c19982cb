// The map store and the robot store on NATS JetStream key-value buckets (storage.engine
// "jetstream", beside jetstream_scan_log.h), shared by the nodes of a cluster. Same semantics as the
// RocksDB stores (map_store.h, robot_store.h), run under the same typed suite.
//
// Layout:
//   bucket MAPSTORE_MAPS          key = map id in hex -> the map record
//   bucket MAPSTORE_<hash of id>  key b.<Morton code, 16 hex digits> -> BE64 version, BE64
//                                 applied, block bytes (a block is one KV value: the server's
//                                 max_payload bounds a block's size, 1 MB by default);
//                                 key n -> the counters, the checkpoint generation and, per robot
//                                 with a checkpoint, the generation it was written in;
//                                 key c.<robot id in hex>.<generation>.<part> -> 512 kB parts of
//                                 the robot's checkpoint
//   bucket MAPSTORE_ROBOTS        key all -> every registered robot (one value: PutAll is one
//                                 compare-and-set write, all or nothing)
//   bucket MAPSTORE_LEASES        key = map id in hex -> the node id holding the map's write
//                                 lease (entries expire lease_ttl_s after their last write)
// Single writer per map: a node takes the map's lease with ClaimWriter or at its first block write (FAILED_PRECONDITION
// naming the holder while another node holds it), renews it every third of its TTL, releases it
// when the store closes, and writes the lease's epoch (the revision it was taken at, which only
// grows) into every block and the counters as a fencing token: a write over a newer epoch is
// FAILED_PRECONDITION, so an owner paused past its lease cannot overwrite its successor. A node
// whose lease was lost writes nothing more to that map.
// Block writes are compare-and-set twice over: the BlockWrite rules on the stored version, and
// the KV revision the check read (another writer in between: ABORTED). PutBatch checks every
// block first, writes the blocks, then the checkpoints under a new generation, then `n` (the
// counters and the generation switch in one write), then drops the checkpoints it replaced.
//
// Known limits: ScanRegion and Changes list every key of the map's bucket
// and read the blocks one request each (no secondary index yet); one KV request per block.
//
// Thread-safety: every method may be called concurrently; writes of one map are serialised in
// this process, and across processes by the KV revisions.
#pragma once

#include <memory>

#include "storage/jetstream_options.h"
#include "storage/map_store.h"
#include "storage/robot_store.h"

namespace mapserver::storage {

class JetStreamMapStore final : public MapStore {
 public:
  // UNAVAILABLE naming the url when no server answers.
  static StatusOr<std::unique_ptr<JetStreamMapStore>> Connect(const JetStreamOptions& options);
  ~JetStreamMapStore() override;

  Status CreateMap(const MapRecord& record) override;
  StatusOr<MapRecord> GetMap(std::string_view map_id) override;
  Status UpdateMap(const MapRecord& record) override;
  StatusOr<std::vector<MapRecord>> ListMaps() override;
  Status DeleteMap(std::string_view map_id) override;
  StatusOr<MapCounters> GetCounters(std::string_view map_id) override;
  StatusOr<std::optional<StoredBlock>> Get(std::string_view map_id, const BlockPos& pos) override;
  StatusOr<std::vector<std::optional<StoredBlock>>> MultiGet(std::string_view map_id,
                                                             std::span<const BlockPos> positions) override;
  Status Put(std::string_view map_id, const BlockWrite& write) override;
  Status PutBatch(std::string_view map_id, std::span<const BlockWrite> writes, const MapCounters& counters,
                  std::span<const RobotCheckpoint> checkpoints = {}) override;
  StatusOr<std::vector<RobotCheckpoint>> Checkpoints(std::string_view map_id) override;
  Status ScanRegion(std::string_view map_id, const BlockBox& box, const BlockVisitor& visit) override;
  Status Changes(std::string_view map_id, uint64_t since_version, const BlockVisitor& visit) override;
  // Writer while this node holds the map's lease; takes it when it is free (also after this
  // node lost it: the caller reloads the map before writing again).
  StatusOr<WriterClaim> ClaimWriter(std::string_view map_id) override;

  // For tests: stops (or resumes) renewing the leases, as a node paused by a long GC or a
  // frozen VM would.
  void PauseLeaseRenewalForTest(bool paused);

  struct Impl;

 private:
  explicit JetStreamMapStore(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

class JetStreamRobotStore final : public RobotStore {
 public:
  static StatusOr<std::unique_ptr<JetStreamRobotStore>> Connect(const JetStreamOptions& options);
  ~JetStreamRobotStore() override;

  Status PutAll(std::span<const RobotRecord> records) override;
  Status Delete(std::string_view map_id, std::string_view robot_id) override;
  StatusOr<std::vector<RobotRecord>> List() override;

  struct Impl;

 private:
  explicit JetStreamRobotStore(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

}  // namespace mapserver::storage
