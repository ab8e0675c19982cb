// `mapeval localize` (issue 20): localization in the server's own 3D map on real scans. A first
// pass builds the map with the true poses through the server's pipeline (its dynamics estimator,
// its MultiClassMap); a second pass gives the pipeline's pose tracker (PoseTracker with
// MapLocalization) the same scans without poses, with the true motion chained with SYNTHETIC
// drift as the robot's odometry, and compares each pose with the truth:
// - tracking: the first frame's pose known (a robot that gave poses and stops);
// - starts with a SYNTHETIC GNSS fix 5 m off, and with no prior: from start frames spread over the
//   set, the frames and compute until the pose is converged, and false convergences (converged
//   farther than false_m or false_deg from the truth); and the scans of each other set searched
//   for in each set's map with no prior (a robot somewhere else: every convergence is false).
// With map_every > 1 only every map_every-th frame goes into the map, and the errors are given
// for the frames in it and the frames not in it apart. The second pass does not integrate.
#pragma once

#include <string>
#include <vector>

namespace mapserver::eval {

struct LocalizeCommandOptions {
  std::string data_dir;
  std::vector<std::string> sets;  // "NAME=DIR:FORMAT" as mapeval lidar-odometry; empty: the shared ones
  std::string estimator = "cnn";  // the first pass's dynamics estimator (DynamicsEstimatorNames)
  // "": the tracking pass gives the frames to the pose tracker alone (no per-point
  // probabilities); an estimator name: to the server's pipeline (RobotPipeline::Prepare) with
  // that estimator, whose probabilities the registration reads (its ms then include the
  // estimator's).
  std::string tracking_estimator;
  // With tracking_estimator: register first with every point, then estimate (the order before
  // MapLocalization::estimate_before_registration).
  bool register_before_estimate = false;
  int map_every = 2;
  // Both passes' scans compensated for the sweep's motion (pipeline::SweepCompensation; the KITTI
  // scans are not).
  bool deskew = true;
  size_t max_frames = 0;  // 0: every frame of a set
  double drift_scale_error = 0.02;
  double drift_yaw_deg_per_100m = 1.0;
  double gnss_offset_m = 5.0;
  int starts = 10;          // start frames per prior
  int max_start_frames = 30;  // a start that has not converged after this many frames failed
  // The registration's (registration::MapLocalizerOptions); empty / 0: its defaults.
  std::vector<double> stages_m;
  double registration_voxel_m = 0.0;
  int max_iterations = 0;
  double false_m = 1.0;
  double false_deg = 3.0;
};

// Prints the report (JSON with as_json); returns the process exit code.
int RunLocalizeCommand(const LocalizeCommandOptions& options, bool as_json);

}  // namespace mapserver::eval
