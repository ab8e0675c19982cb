// Scans with per-point ground truth, as every evaluation of mapeval consumes them: real labelled
// scans (readers/labelled_scans.h) or the synthetic street scene (synthetic_scene.h). The
// measurement source adds the per-point probabilities.
// Thread-safety: plain value types.
#pragma once

#include <vector>

#include "readers/labelled_scans.h"
#include "server/core/dynamics/range_image.h"
#include "tests/eval/dynamics_source.h"

namespace mapserver::eval {

using readers::CountLabelled;
using readers::KittiLoadOptions;
using readers::KittiSequenceInfo;
using readers::LabelledScan;
using readers::LoadKittiTracking;

// Fills `probabilities` of every scan from `source` (scan id = frame).
void ApplySource(const DynamicsSource& source, std::vector<LabelledScan>& scans);

// A scan of a sensor with fewer beams, derived from a real HDL-64 scan (issue 19): each point's
// ring is taken as its row in the 64-row range image of `hdl64` (its elevation, binned evenly over
// the vertical field of view), and only the points of every `keep_every`-th ring are kept (2: a
// 32-beam, 4: a 16-beam scan of the same field of view), with their truth, labels, objects and
// probabilities. Points that do not project are dropped. `keep_every` >= 1.
LabelledScan KeepEveryNthRing(const LabelledScan& scan, int keep_every, const dynamics::RangeImageConfig& hdl64);

}  // namespace mapserver::eval
