// Real scans of kitti-tracking-0000 for the pipeline's tests.
#pragma once

#include <vector>

#include "common/status.h"
#include "readers/labelled_scans.h"
#include "tests/testdata/testdata.h"

namespace mapserver::pipeline {

// Scans first..first + count - 1 of kitti-tracking-0000, with the ground.
inline StatusOr<std::vector<readers::LabelledScan>> TrackingScans(int first, int count) {
  readers::KittiLoadOptions o;
  o.first_scan = first;
  o.num_scans = count;
  o.remove_ground = false;
  return readers::LoadKittiTracking(testdata::DataPath("kitti-tracking-0000"), o);
}

}  // namespace mapserver::pipeline
