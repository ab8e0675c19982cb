// Where and how the JetStream storage connects (storage/jetstream_*.h).
#pragma once

#include <cstdint>
#include <string>

namespace mapserver::storage {

struct JetStreamOptions {
  // One server, or a cluster's servers separated by commas.
  std::string url = "nats://127.0.0.1:4222";
  int replicas = 1;                 // stream and KV replicas (3 on a 3-server cluster)
  double duplicate_window_s = 120;  // the scan log's Nats-Msg-Id window; later resends hit its KV
  double request_timeout_s = 5;     // each JetStream request
  // A map's scan log holds at most this many bytes (frames not yet flushed into the map store);
  // beyond, appends are refused (RESOURCE_EXHAUSTED, nothing stored, nothing acknowledged)
  // rather than older frames dropped, and a full disk cannot stall the stream.
  int64_t max_log_bytes = int64_t{1} << 30;
  // The map store's single-writer leases (jetstream_map_store.h): who this node is ("" = host
  // name and process id) and how long a lease lives without renewal (renewed every third of it).
  std::string node_id;
  double lease_ttl_s = 10;
};

}  // namespace mapserver::storage
