// The three stores on one NATS JetStream deployment, opened together (storage.engine:
// jetstream; server/data_dir.h): the scan log (jetstream_scan_log.h), the map store and the robot
// store (jetstream_map_store.h). Each keeps a connection of its own.
// Thread-safety: as the stores'.
#pragma once

#include <memory>

#include "storage/jetstream_map_store.h"
#include "storage/jetstream_scan_log.h"

namespace mapserver::storage {

struct JetStreamStorage {
  std::unique_ptr<JetStreamScanLog> scan_log;
  std::unique_ptr<JetStreamMapStore> map_store;
  std::unique_ptr<JetStreamRobotStore> robot_store;

  // UNAVAILABLE naming the url when no server answers.
  static StatusOr<std::unique_ptr<JetStreamStorage>> Open(const JetStreamOptions& options) {
    auto out = std::make_unique<JetStreamStorage>();
    auto log = JetStreamScanLog::Connect(options);
    if (!log.ok()) return log.status();
    auto store = JetStreamMapStore::Connect(options);
    if (!store.ok()) return store.status();
    auto robots = JetStreamRobotStore::Connect(options);
    if (!robots.ok()) return robots.status();
    out->scan_log = std::move(*log);
    out->map_store = std::move(*store);
    out->robot_store = std::move(*robots);
    return out;
  }
};

}  // namespace mapserver::storage
