// KITTI Velodyne scans: `velodyne/NNNNNN.bin`, little-endian float32 x, y, z, reflectance per
// point (16 bytes a point, no header).
// Thread-safety: free functions without shared state.
#pragma once

#include <string>
#include <string_view>

#include "common/scan.h"
#include "common/status.h"

namespace mapserver::readers {

inline constexpr size_t kKittiVelodyneRecordBytes = 16;

// Reads a KITTI `.bin` scan. Points are in the Velodyne frame (x forward, y left, z up) [m],
// intensity is KITTI reflectance (0..1); no ring, timestamp 0, sensor_id "velodyne".
// Errors: NOT_FOUND for a missing file; DATA_LOSS when the size is not a multiple of 16 (the
// message names the byte offset of the partial last record).
StatusOr<Scan> ReadKittiVelodyneBin(const std::string& path);

// Same on bytes already in memory; `name` stands for the file in error messages.
StatusOr<Scan> ParseKittiVelodyneBin(std::string_view data, const std::string& name);

// Writes `scan` as a KITTI `.bin` (ring and time are not stored). Errors: UNAVAILABLE on I/O.
Status WriteKittiVelodyneBin(const std::string& path, const Scan& scan);

}  // namespace mapserver::readers
