// Writes the SYNTHETIC street scene (synthetic_scene.h) as a KITTI odometry folder, so that the
// replay tools treat it like real data: `velodyne/NNNNNN.bin` (float32 x, y, z, intensity),
// `poses.txt` (the sensor poses as 3x4 rows), `calib.txt` (Tr = identity: the Velodyne is the
// camera frame) and a README.txt that says the data is synthetic. `mapeval synthetic-scene`
// runs it; `deploy/run-demo.sh` replays it where no real KITTI folder exists.
// Thread-safety: free function.
#pragma once

#include <string>

#include "common/status.h"
#include "tests/eval/synthetic_scene.h"

namespace mapserver::eval {

// Writes scans 1..options().num_scans of `street` into `dir` (created; existing files of the
// same names replaced). UNAVAILABLE naming the file that could not be written.
Status WriteSyntheticStreetAsKittiOdometry(const SyntheticStreet& street, const std::string& dir);

}  // namespace mapserver::eval
