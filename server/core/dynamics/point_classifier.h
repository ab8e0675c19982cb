// Per-point classifiers on feature vectors (thesis ch. 4.3.2, Fig. 4.9): OpenCV random forest
// (ml::RTrees, the default), boosting (ml::Boost) and SVM (ml::SVM) for comparison. Training
// samples the same number of rows per class (ch. 5.4.5: the forest is sensitive to class
// imbalance). Probabilities: forest = share of tree votes per class; boosting and SVM = a
// logistic of their decision value (one-vs-rest for more than 2 classes), normalised.
// The logistic is fitted per binary model on its training rows (Platt scaling), so its sign and
// scale need no knowledge of OpenCV's conventions. The SVM sees features standardised with the
// training rows' mean and deviation (stored with the model). The forest's trees are copied into
// a flat array after training / loading and evaluated by our own loop (same splits as OpenCV).
//
// File: a cv::FileStorage map with `mapserver_point_classifier` {format_version, kind, dims,
// num_classes}, the standardisation, the calibrations and the OpenCV model(s) as written by
// cv::ml (`model_0`, `model_1`, ...). ".gz" at the end of the name compresses.
//
// Thread-safety: Predict* are const and may run concurrently; Train/Load build a new object.
#pragma once

#include <cstdint>
#include <memory>
#include <span>
#include <string>
#include <vector>

#include "common/status.h"

namespace mapserver::dynamics {

enum class ClassifierKind { kRandomForest, kBoosting, kSvm };
const char* ClassifierKindName(ClassifierKind kind);  // "forest", "boosting", "svm"

struct ClassifierTrainOptions {
  ClassifierKind kind = ClassifierKind::kRandomForest;
  int num_trees = 40;  // forest trees / boosting weak learners
  int max_depth = 14;
  int min_samples_per_leaf = 5;  // OpenCV's min sample count: nodes with fewer rows are not split
  size_t samples_per_class = 20000;  // class-balanced sampling (fewer when a class has fewer)
  uint64_t seed = 1;
  // SVM only: C and the RBF gamma (0: 1 / dims) on standardised features.
  double svm_c = 1.0;
  double svm_gamma = 0.0;
  Status Validate() const;
};

// Class-balanced sampling (ch. 5.4.5): per class the same number n of row indices, drawn without
// replacement with `seed`, n = min(samples_per_class, rows of the smallest class). Classes without
// rows are ignored. Result sorted by class, then in drawn order.
std::vector<size_t> ClassBalancedSample(std::span<const int> labels, int num_classes, size_t samples_per_class,
                                        uint64_t seed);

class PointClassifier {
 public:
  ~PointClassifier();
  PointClassifier(PointClassifier&&) noexcept;
  PointClassifier& operator=(PointClassifier&&) noexcept;

  // `features`: rows x dims row-major; `labels`: per row a class in [0, num_classes).
  // Errors: INVALID_ARGUMENT for bad sizes, labels or options (naming them), or a class without rows.
  static StatusOr<PointClassifier> Train(std::span<const float> features, int dims, std::span<const int> labels,
                                         int num_classes, const ClassifierTrainOptions& options);
  // OpenCV FileStorage file (.yml, .yml.gz, .xml); the kind, dims and classes are stored with it.
  static StatusOr<PointClassifier> Load(const std::string& path);
  Status Save(const std::string& path) const;

  // Per row num_classes probabilities summing to 1, row-major (rows * num_classes). Empty when
  // features.size() != rows * dims() (a programmer error).
  std::vector<float> PredictProbabilities(std::span<const float> features, int rows) const;

  ClassifierKind kind() const;
  int dims() const;
  int num_classes() const;

 private:
  struct Impl;
  explicit PointClassifier(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

}  // namespace mapserver::dynamics
