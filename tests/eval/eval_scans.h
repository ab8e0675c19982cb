// Scans with per-point ground truth, as every evaluation of mapeval consumes them: real labelled
// scans (readers/labelled_scans.h) or the synthetic street scene (synthetic_scene.h). The
// measurement source adds the per-point probabilities.
// Thread-safety: plain value types.
#pragma once

#include <vector>

#include "readers/labelled_scans.h"
#include "server/core/dynamics/range_image.h"
#include "tests/eval/dynamics_source.h"
#include "training/cnn/cnn_dataset.h"

namespace mapserver::eval {

using readers::CountLabelled;
using readers::KittiLoadOptions;
using readers::KittiSequenceInfo;
using readers::LabelledScan;
using readers::LoadKittiTracking;

// Fills `probabilities` of every scan from `source` (scan id = frame).
void ApplySource(const DynamicsSource& source, std::vector<LabelledScan>& scans);

// KeepEveryNthRing (training/cnn/cnn_dataset.h): the 32- and 16-beam scans derived from the HDL-64.
using training::KeepEveryNthRing;

}  // namespace mapserver::eval
