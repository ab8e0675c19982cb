// `mapbench changes`: bytes per scan of each form of the change stream. A mapserver started in
// this process; one robot sends the real kitti-tracking-0000 frames (OXTS poses provided) over
// loopback gRPC one at a time; after each scan is integrated, five readers take the blocks it
// changed (since_version = scan - 1): HTTP /changes with JSON cells, with packed cells in base64
// (format=binary) and keys only (cells=false), gRPC StreamChanges with packed cells and keys
// only. Reported: bytes per scan and per block for each, and as a share of the JSON form. HTTP
// bytes are the body as received (chunk framing included), gRPC bytes the serialized messages.
// Thread-safety: one call at a time (it starts its own server and threads).
#pragma once

#include <string>

namespace mapserver::bench {

struct ChangesBenchOptions {
  std::string data_dir;           // the shared data folder (kitti-tracking-0000 inside)
  int frames = 30;                // real frames replayed (the sequence has 100)
  std::string estimator = "cnn";  // the server's dynamics.estimator
};

// Prints JSON (as_json) or a table; returns the process exit code (0 ok, 1 on a failure).
int RunChangesBench(const ChangesBenchOptions& options, bool as_json);

}  // namespace mapserver::bench
