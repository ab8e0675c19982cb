// `mapeval dynamics`: the dynamics estimators on real labelled scans held out from training
// (thesis ch. 4.4, 5.4.4, 7.4.2; Fig. 4.9 comparisons): per-class IoU, confusion matrix, PR curve
// with equal-error rate, ms per scan; PR curves saved as PNG.
#pragma once

#include <string>
#include <vector>

namespace mapserver::eval {

struct DynamicsCommandOptions {
  std::string data_dir;
  std::string model_dir;      // empty: the committed defaults
  std::string compare_dir;    // optional: boosting_2class.yml.gz / svm_2class.yml.gz (Fig. 4.9)
  std::string png_dir = ".";  // where the PR-curve PNGs go
  std::vector<std::string> methods;  // empty: every estimator whose model exists
  int tracking_first_test_scan = 70;  // the temporal split: train 0..69, test 70..99
  int warmup_scans = 6;               // earlier scans fed for the motion history, not scored
  bool quick = false;                 // tracking test scans 70..79 only, other sets skipped
  // The map-evidence fusion (issue 19): every method is also run as "<method>+map", fused with
  // the map built from the scans before each test scan. Empty: the committed
  // models/dynamics/map_evidence.json; "none": off.
  std::string map_evidence_model;
  // Beam counts to score at (issue 19): 64 = the real HDL-64 scans; 32, 16 = scans derived from
  // them by keeping every 2nd / 4th ring (eval_scans.h KeepEveryNthRing).
  std::vector<int> beams{64};
  // The estimators' range image at fewer beams: "sensor" (one row per beam, as a server with
  // dynamics.range_image set for that sensor projects) or "hdl64" (the 64 rows, some empty).
  std::string beams_image = "sensor";
  // Sets given explicitly instead of the shared data's four (issue 21): "NAME=DIR:FORMAT" with
  // FORMAT kitti-tracking (or a KITTI raw drive with labels), semantic-kitti, kitti-object or
  // squeezeseg. A tracking set is scored from its warmup_scans-th scan on.
  std::vector<std::string> sets;
};

// Prints the report (JSON with as_json); returns the process exit code.
int RunDynamicsCommand(const DynamicsCommandOptions& options, bool as_json);

}  // namespace mapserver::eval
