// `mapbench frames`: what each point encoding of ScanFrame (common/point_codec.h) costs on the
// real kitti-tracking-0000 frames (OXTS poses provided, as mapctl replay sends them): bytes of
// the points and of the whole serialized ScanFrame (what the wire carries and the scan log
// stores, see server/service/ingest_session.cc), encode and decode ms per frame (the client's
// EncodePoints, the server's DecodePoints, one thread), and the largest quantisation error.
// For float32 and the client's default the frames are also appended to a RocksDB scan log in a
// fresh /tmp folder (synced, as the server appends them) and read back: bytes per record, bytes
// on disk per frame, ms per synced append.
// Thread-safety: one call at a time.
#pragma once

#include <string>
#include <vector>

namespace mapserver::bench {

struct FramesBenchOptions {
  std::string data_dir;  // the shared data folder (kitti-tracking-0000 inside)
  int frames = 100;      // real frames (the sequence has 100)
  std::vector<int> zstd_levels{1, 3, 9};
};

// Prints JSON (as_json) or a table; returns the process exit code (0 ok, 1 on a failure).
int RunFramesBench(const FramesBenchOptions& options, bool as_json);

}  // namespace mapserver::bench
