// Where and how the JetStream storage connects (storage/jetstream_*.h).
#pragma once

#include <string>

namespace mapserver::storage {

struct JetStreamOptions {
  std::string url = "nats://127.0.0.1:4222";
  int replicas = 1;                 // stream and KV replicas (3 on a 3-server cluster)
  double duplicate_window_s = 120;  // the scan log's Nats-Msg-Id window; later resends hit its KV
  double request_timeout_s = 5;     // each JetStream request
};

}  // namespace mapserver::storage
