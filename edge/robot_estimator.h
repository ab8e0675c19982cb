// Estimation on the robot (issue 17): the server's dynamics estimators run in the robot's own
// process and fill IngestFrame.probabilities before the frame is sent, so that the server skips
// its estimator (ScanFrame.probabilities). A module above client/ and the estimators: the client
// library stays free of server code (the include check), tools that want it (mapctl replay
// --estimate-on-client) link this.
// Thread-safety: the returned function keeps the estimator's motion history: call it from one
// thread, frames in order (IngestSession::Send does).
#pragma once

#include <functional>
#include <string>

#include "client/ingest_session.h"
#include "common/status.h"
#include "server/core/dynamics/range_image.h"

namespace mapserver::edge {

// What runs on the robot: an estimator name of dynamics.estimator ("cnn", "forest", "diffseq",
// ...) and its model folder ("": the committed models).
struct RobotEstimatorOptions {
  std::string estimator = "cnn";
  std::string model_dir;
  // The sensor's range image (the server's dynamics.range_image): the CNN takes the per-sensor
  // model for its rows where one exists (dynamics/estimators.h CnnModelPathFor).
  dynamics::RangeImageConfig image;
};

// A hook for client::IngestOptions::estimate: estimates each frame's probabilities with the
// frame's T_map_sensor as the motion prior's pose (no pose: no motion evidence) and names them
// "<estimator> on the robot". Errors: INVALID_ARGUMENT naming the estimator or model folder.
StatusOr<std::function<Status(client::IngestFrame& frame)>> MakeRobotEstimator(const RobotEstimatorOptions& options);

}  // namespace mapserver::edge
