// The dynamics estimators behind DynamicsEstimator (estimator.h) and the factory that builds one
// from configuration.
//
//   name            classes  what it uses                                    thesis
//   all-static      1        nothing: every point static                      (trivial baseline)
//   diffseq         2        motion prior only: {1 - m, 0, m}                ch. 4.4 baseline
//   forest          2        34 features + random forest: {1 - f, f, 0}      ch. 4.3
//   forest-3class   3        34 features + motion prior + random forest     ch. 4.3 / 7.4.2
//   combined        3        mean of {1 - f, f, 0} and {1 - m, 0, m}         ch. 4.4 ("mean of both")
//   cnn             3        CNN on rangeDiff/intensity/height/precompMotion ch. 5.3, 7.3.1
//
// 2-class estimators put "dynamic" on movable (the forest cannot tell moving from parked) or on
// moving (the motion prior only sees motion). Points that could not be projected (non-finite or
// at the origin) are static with certainty.
// Thread-safety: see estimator.h (one instance per sensor stream); models are loaded per instance.
#pragma once

#include <memory>
#include <string>
#include <vector>

#include "server/core/dynamics/estimator.h"
#include "server/core/dynamics/features.h"
#include "server/core/dynamics/motion_prior.h"
#include "server/core/dynamics/range_image.h"

namespace mapserver::dynamics {

inline constexpr char kAllStaticEstimator[] = "all-static";
inline constexpr char kDiffSeqEstimator[] = "diffseq";
inline constexpr char kForestEstimator[] = "forest";
inline constexpr char kForest3ClassEstimator[] = "forest-3class";
inline constexpr char kCombinedEstimator[] = "combined";
inline constexpr char kCnnEstimator[] = "cnn";

// Model files inside DynamicsConfig::model_dir.
inline constexpr char kForest2ClassModelFile[] = "forest_2class.yml.gz";
inline constexpr char kForest3ClassModelFile[] = "forest_3class.yml.gz";
inline constexpr char kCnnModelFile[] = "cnn.onnx";

// The CNN file for a sensor's range image: `cnn_<rows>rows.onnx` in `model_dir` where one was
// trained for a sensor of that many rows (a per-sensor model, e.g. the committed 32- and 16-row
// ones, trained on scans DERIVED from the HDL-64), else kCnnModelFile, which shows each row of a
// sensor of fewer rows as several of its own (estimators.cc ModelRowsPerSensorRow).
std::string CnnModelPathFor(const std::string& model_dir, const RangeImageConfig& image);
// The forest file (2 or 3 classes) for a sensor's range image: `forest_<N>class_<rows>rows.yml.gz`
// where one was trained for that many rows (train_dynamics_forest --beams), else the default.
std::string ForestModelPathFor(const std::string& model_dir, int num_classes, const RangeImageConfig& image);

struct DynamicsConfig {
  std::string estimator = kCnnEstimator;
  // Folder of the trained models; empty = the project's committed defaults (models/dynamics).
  std::string model_dir;
  // The CNN's output block computed in C++ (CnnModel::Options::fuse_output_tail); false runs
  // every layer in OpenCV (same probabilities to ~1e-7, 13-16 ms slower per scan).
  bool cnn_output_block_in_cpp = true;
  // Map-aware evidence (issue 19, server/core/mapping/map_evidence.h): every frame's
  // probabilities, the server's or the robot's, are fused with what the map holds at its points
  // before it is integrated (in scan-log order, so that recovery replays the same fusion). The
  // frame's probabilities source then ends in "+map".
  bool map_evidence = false;
  // The fusion's weights; empty = map_evidence.json in the model folder.
  std::string map_evidence_model;
  RangeImageConfig image;
  MotionPriorOptions motion;
  FeatureOptions features;
  // OK when the estimator name is known and every option is valid (errors name the field).
  Status Validate() const;
  std::string ResolvedModelDir() const;
};

std::vector<std::string> DynamicsEstimatorNames();

// Threads OpenCV may use inside one model evaluation (CNN inference, forests). Process-wide
// (cv::setNumThreads); values below 1 are taken as 1.
void SetInferenceThreads(int threads);

class PointClassifier;
// A feature-based estimator around any trained classifier (forest, boosting or SVM; Fig. 4.9
// comparisons): 2 classes on the 34 features, 3 classes on the 34 features + motion prior, chosen
// by the classifier's dims. `name` is what Name() returns. INVALID_ARGUMENT for other dims.
StatusOr<std::unique_ptr<DynamicsEstimator>> MakeClassifierEstimator(PointClassifier classifier,
                                                                     const DynamicsConfig& config,
                                                                     const std::string& name);

// Builds the named estimator and loads its models. Errors: INVALID_ARGUMENT for a bad config,
// NOT_FOUND / INVALID_ARGUMENT from the model loaders (naming the file).
StatusOr<std::unique_ptr<DynamicsEstimator>> MakeDynamicsEstimator(const DynamicsConfig& config);

}  // namespace mapserver::dynamics
