#include "server/cluster_sync.h"

#include <spdlog/spdlog.h>

#include <utility>
#include <vector>

namespace mapserver {

ClusterSync::ClusterSync(MapRuntime& runtime, IngestHub& hub, ClusterSyncOptions options)
    : runtime_(runtime), hub_(hub), options_(std::move(options)) {}

ClusterSync::~ClusterSync() { Stop(); }

Status ClusterSync::ClaimAll() {
  for (const MapSettings& settings : runtime_.ListMaps()) {
    StatusOr<std::shared_ptr<MapHandle>> map = runtime_.FindMap(settings.map_id);
    if (!map.ok()) continue;  // deleted meanwhile
    StatusOr<storage::WriterClaim> claim = runtime_.map_store().ClaimWriter(settings.map_id);
    if (!claim.ok()) return claim.status();
    if (claim->writer) {
      epochs_[settings.map_id] = claim->epoch;
    } else {
      MAPSERVER_RETURN_IF_ERROR(runtime_.SetWriter(**map, false));  // nothing integrated yet
      spdlog::info("map {}: written by node '{}'; this node appends and reads", settings.map_id, claim->holder);
    }
  }
  return Status::Ok();
}

void ClusterSync::Start() {
  std::lock_guard lock(mutex_);
  if (thread_.joinable() || stopping_) return;
  thread_ = std::thread([this] { Run(); });
}

void ClusterSync::Stop() {
  {
    std::lock_guard lock(mutex_);
    stopping_ = true;
  }
  wake_.notify_all();
  if (thread_.joinable()) thread_.join();
}

ClusterSyncCounters ClusterSync::counters() const {
  std::lock_guard lock(mutex_);
  return counters_;
}

std::map<std::string, ClusterMapStatus> ClusterSync::map_status() const {
  std::lock_guard lock(mutex_);
  return status_;
}

void ClusterSync::Run() {
  const auto fill_period = std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(options_.fill_period_s));
  const auto claim_period = std::chrono::duration_cast<Clock::duration>(std::chrono::duration<double>(options_.claim_period_s));
  Clock::time_point next_claim = Clock::now() + claim_period;
  std::unique_lock lock(mutex_);
  while (!stopping_) {
    lock.unlock();
    FillWriters();
    if (Clock::now() >= next_claim) {
      ClaimAndRefresh();
      next_claim = Clock::now() + claim_period;
    }
    lock.lock();
    wake_.wait_for(lock, fill_period, [this] { return stopping_; });
  }
}

void ClusterSync::FillWriters() {
  for (const MapSettings& settings : runtime_.ListMaps()) {
    StatusOr<std::shared_ptr<MapHandle>> map = runtime_.FindMap(settings.map_id);
    if (!map.ok() || !(*map)->writer()) continue;
    StatusOr<size_t> queued = hub_.FillFromLog(*map);
    std::lock_guard lock(mutex_);
    if (queued.ok()) {
      counters_.frames_from_log += *queued;
    } else {
      ++counters_.errors;
      spdlog::warn("map {}: frames of other nodes not read from the log: {}", settings.map_id,
                   queued.status().ToString());
    }
  }
}

void ClusterSync::ClaimAndRefresh() {
  const auto failed = [this](const std::string& what, const Status& status) {
    std::lock_guard lock(mutex_);
    ++counters_.errors;
    spdlog::warn("cluster: {}: {}", what, status.ToString());
  };
  if (StatusOr<std::vector<std::shared_ptr<MapHandle>>> loaded = runtime_.LoadNewMaps(); !loaded.ok()) {
    failed("maps of other nodes not loaded", loaded.status());
  }
  if (Status robots = runtime_.RefreshRobots(); !robots.ok()) failed("robot registrations not read", robots);
  std::map<std::string, ClusterMapStatus> status;
  for (const MapSettings& settings : runtime_.ListMaps()) {
    StatusOr<std::shared_ptr<MapHandle>> map = runtime_.FindMap(settings.map_id);
    if (!map.ok()) continue;
    StatusOr<ClusterMapStatus> claimed = Claim(*map);
    if (!claimed.ok()) {
      failed("map " + settings.map_id, claimed.status());
      continue;
    }
    status[settings.map_id] = *claimed;
  }
  std::lock_guard lock(mutex_);
  status_ = std::move(status);
}

StatusOr<ClusterMapStatus> ClusterSync::Claim(const std::shared_ptr<MapHandle>& map) {
  StatusOr<storage::WriterClaim> claim = ClaimRole(map);
  if (!claim.ok()) return claim.status();
  ClusterMapStatus status;
  status.writer = map->writer();
  status.holder = claim->holder;
  const std::string& id = map->info().map_id;
  StatusOr<storage::LogStats> log = runtime_.scan_log().Stats(id);
  if (!log.ok()) return log.status();
  status.log_last_position = log->last_position;
  status.log_bytes = log->stored_bytes;
  status.applied_position = status.writer ? hub_.taken_position(id) : runtime_.applied_position(*map);
  return status;
}

StatusOr<storage::WriterClaim> ClusterSync::ClaimRole(const std::shared_ptr<MapHandle>& map) {
  const std::string& id = map->info().map_id;
  StatusOr<storage::WriterClaim> claim = runtime_.map_store().ClaimWriter(id);
  if (!claim.ok()) return claim.status();
  const auto known = epochs_.find(id);
  // A map created here was claimed by CreateMap: its first epoch is learnt here.
  if (map->writer() && claim->writer && known == epochs_.end()) epochs_[id] = claim->epoch;
  if (map->writer() && (!claim->writer || epochs_[id] != claim->epoch)) {
    // Lost (another node holds it now), or expired and taken again: either way the store may
    // hold another writer's blocks.
    spdlog::warn("map {}: this node lost its write lease (now held by '{}')", id, claim->holder);
    {
      std::lock_guard lock(mutex_);
      ++counters_.leases_lost;
    }
    epochs_.erase(id);
    if (Status reader = runtime_.SetWriter(*map, false); !reader.ok()) {
      spdlog::critical("{}", reader.ToString());
      if (options_.on_lost_writer) options_.on_lost_writer(id);
      return reader;
    }
  }
  if (claim->writer && !map->writer()) {
    MAPSERVER_RETURN_IF_ERROR(TakeOver(map, claim->epoch));
  } else if (!map->writer()) {
    const auto refresh_period = std::chrono::duration_cast<Clock::duration>(
        std::chrono::duration<double>(options_.refresh_period_s));
    const Clock::time_point now = Clock::now();
    if (auto last = refreshed_.find(id); last != refreshed_.end() && now - last->second < refresh_period) return claim;
    MAPSERVER_RETURN_IF_ERROR(runtime_.RefreshFromStore(*map));
    refreshed_[id] = now;
    std::lock_guard lock(mutex_);
    ++counters_.refreshes;
  }
  return claim;
}

Status ClusterSync::StampCounters(MapHandle& map) {
  const std::string& map_id = map.info().map_id;
  Status stamped = Status::Ok();
  for (int attempt = 0; attempt < 3; ++attempt) {  // the old writer may still store its last batch
    StatusOr<storage::MapCounters> counters = runtime_.map_store().GetCounters(map_id);
    if (!counters.ok()) return counters.status();
    // Counters older than this node's copy are a wrong read (stamping them would set the map
    // back): the takeover waits for the next claim.
    MAPSERVER_RETURN_IF_ERROR(CheckCountersNotBehind(map_id, *counters, map.map().version(), map.map().scan_count()));
    stamped = runtime_.map_store().PutBatch(map_id, {}, *counters);
    if (stamped.ok()) return stamped;
  }
  return stamped;
}

Status ClusterSync::TakeOver(const std::shared_ptr<MapHandle>& map, uint64_t epoch) {
  const std::string& id = map->info().map_id;
  // Fence the old writer first: the counters stamped with the new epoch refuse its next batch
  // (every batch checks them before writing a block), so the store is final from here on up to
  // its applied position, and the log holds the rest.
  MAPSERVER_RETURN_IF_ERROR(StampCounters(*map));
  MAPSERVER_RETURN_IF_ERROR(runtime_.RefreshFromStore(*map, /*always=*/true));
  StatusOr<std::vector<storage::RobotCheckpoint>> checkpoints = runtime_.map_store().Checkpoints(id);
  if (!checkpoints.ok()) return checkpoints.status();
  const storage::LogPosition applied = runtime_.applied_position(*map);
  MAPSERVER_RETURN_IF_ERROR(hub_.TakeOver(map, applied, *checkpoints));
  MAPSERVER_RETURN_IF_ERROR(runtime_.SetWriter(*map, true));
  epochs_[id] = epoch;
  spdlog::info("map {}: this node took over writing it (lease epoch {}); replaying the log after position {}", id,
               epoch, applied);
  std::lock_guard lock(mutex_);
  ++counters_.lease_takeovers;
  return Status::Ok();
}

}  // namespace mapserver
