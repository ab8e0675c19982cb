#include "server/core/dynamics/estimators.h"

#include <algorithm>
#include <chrono>
#include <optional>
#include <opencv2/core.hpp>

#include "common/model_files.h"
#include "server/core/dynamics/cnn_model.h"
#include "server/core/dynamics/point_classifier.h"

#ifndef MAPSERVER_DEFAULT_MODEL_DIR
#define MAPSERVER_DEFAULT_MODEL_DIR "models"
#endif

namespace mapserver::dynamics {

void SetInferenceThreads(int threads) { cv::setNumThreads(std::max(1, threads)); }

namespace {

using Clock = std::chrono::steady_clock;

double MsSince(Clock::time_point start) {
  return std::chrono::duration<double, std::milli>(Clock::now() - start).count();
}

// Projects the frame and times it (range image and modalities are one pass: the projection
// accumulates the per-pixel sums, the modality loop finishes them; reported together as
// range_image_ms, the rangeDiff share is not separable without a second pass).
StatusOr<RangeImage> TimedProjection(const DynamicsFrame& frame, const RangeImageConfig& config,
                                     DynamicsStageTimes* times) {
  const auto t0 = Clock::now();
  StatusOr<RangeImage> image = ProjectToRangeImage(frame.points_sensor, config, frame.rings);
  times->range_image_ms = MsSince(t0);
  return image;
}

// Per point from per-pixel class probabilities (pixel-major, `classes` per pixel); points
// without a pixel are static.
DynamicProbabilitiesPerPoint BackProjectProbabilities(const RangeImage& image, std::span<const float> per_pixel,
                                                      int classes) {
  DynamicProbabilitiesPerPoint out(image.pixel_of_point.size(), DynamicProbabilities::Certain(DynamicType::kStatic));
  const size_t k = static_cast<size_t>(classes);
  for (size_t i = 0; i < out.size(); ++i) {
    const int32_t px = image.pixel_of_point[i];
    if (px < 0) continue;
    const float* p = per_pixel.data() + static_cast<size_t>(px) * k;
    out[i] = DynamicProbabilities::Normalized(p[0], p[1], classes > 2 ? p[2] : 0.f);
  }
  return out;
}

class AllStatic final : public DynamicsEstimator {
 public:
  std::string Name() const override { return kAllStaticEstimator; }
  StatusOr<DynamicProbabilitiesPerPoint> Estimate(const DynamicsFrame& frame) override {
    times_ = {};
    return DynamicProbabilitiesPerPoint(frame.points_sensor.size(), DynamicProbabilities::Certain(DynamicType::kStatic));
  }
};

// The motion prior of one frame, per pixel, timed.
std::vector<float> TimedMotion(MotionPrior& prior, const DynamicsFrame& frame, const RangeImage& image,
                               DynamicsStageTimes* times) {
  const auto t0 = Clock::now();
  std::vector<float> m = prior.ScorePixels(frame, image);
  times->motion_prior_ms = MsSince(t0);
  return m;
}

class DiffSeq final : public DynamicsEstimator {
 public:
  explicit DiffSeq(const DynamicsConfig& c) : image_config_(c.image), prior_(c.motion, c.image) {}
  std::string Name() const override { return kDiffSeqEstimator; }
  void Reset() override { prior_.Reset(); }
  EstimatorHistory History() const override { return prior_.History(); }
  void RestoreHistory(EstimatorHistory history) override { prior_.Restore(std::move(history)); }
  StatusOr<DynamicProbabilitiesPerPoint> Estimate(const DynamicsFrame& frame) override {
    times_ = {};
    StatusOr<RangeImage> image = TimedProjection(frame, image_config_, &times_);
    if (!image.ok()) return image.status();
    const std::vector<float> m = TimedMotion(prior_, frame, *image, &times_);
    const auto t0 = Clock::now();
    DynamicProbabilitiesPerPoint out(frame.points_sensor.size(), DynamicProbabilities::Certain(DynamicType::kStatic));
    for (size_t i = 0; i < out.size(); ++i) {
      const int32_t px = image->pixel_of_point[i];
      if (px < 0) continue;
      const float s = m[static_cast<size_t>(px)];
      out[i] = {1.f - s, 0.f, s};
    }
    times_.back_projection_ms = MsSince(t0);
    return out;
  }

 private:
  RangeImageConfig image_config_;
  MotionPrior prior_;
};

// Features (+ optionally the motion prior as one more column) and the classifier's probabilities
// per feature row.
class ForestCore {
 public:
  ForestCore(PointClassifier classifier, const DynamicsConfig& c, bool with_motion)
      : classifier_(std::move(classifier)), features_(c.features), with_motion_(with_motion) {}

  // Per point the classifier's class probabilities (num_classes per point, point-major);
  // points without a feature row get static.
  StatusOr<std::vector<float>> PerPoint(const DynamicsFrame& frame, const RangeImage& image,
                                        std::span<const float> motion_pixels, DynamicsStageTimes* times) const {
    const auto t0 = Clock::now();
    StatusOr<FeatureMatrix> f = ComputeFeatures(frame.points_sensor, image, features_);
    if (!f.ok()) return f.status();
    std::vector<float> rows;
    int dims = kNumPointFeatures;
    if (with_motion_) {
      // As the training tool: each row gets the motion score of its point's pixel.
      rows = AppendPerPointValue(*f, MotionPrior::PerPoint(image, motion_pixels));
      dims = kNumPointFeaturesWithMotion;
    }
    times->features_ms = MsSince(t0);
    if (dims != classifier_.dims()) {
      return InvalidArgumentError("forest model: expects " + std::to_string(classifier_.dims()) +
                                  " features per point, the estimator computes " + std::to_string(dims));
    }
    const auto t1 = Clock::now();
    const std::vector<float> probs =
        classifier_.PredictProbabilities(with_motion_ ? std::span<const float>(rows) : std::span<const float>(f->values), f->rows);
    times->inference_ms = MsSince(t1);
    const auto t2 = Clock::now();
    const size_t k = static_cast<size_t>(classifier_.num_classes());
    std::vector<float> out(f->row_of_point.size() * k, 0.f);
    for (size_t i = 0; i < f->row_of_point.size(); ++i) {
      const int32_t r = f->row_of_point[i];
      if (r < 0) {
        out[i * k] = 1.f;
        continue;
      }
      std::copy_n(probs.begin() + static_cast<std::ptrdiff_t>(static_cast<size_t>(r) * k), k,
                  out.begin() + static_cast<std::ptrdiff_t>(i * k));
    }
    times->back_projection_ms = MsSince(t2);
    return out;
  }
  int num_classes() const { return classifier_.num_classes(); }

 private:
  PointClassifier classifier_;
  FeatureOptions features_;
  bool with_motion_;
};

class Forest final : public DynamicsEstimator {
 public:
  Forest(PointClassifier classifier, const DynamicsConfig& c, bool three_class, std::string name = "")
      : name_(std::move(name)),
        image_config_(c.image),
        core_(std::move(classifier), c, three_class),
        three_class_(three_class),
        prior_(c.motion, c.image) {}
  std::string Name() const override {
    if (!name_.empty()) return name_;
    return three_class_ ? kForest3ClassEstimator : kForestEstimator;
  }
  void Reset() override { prior_.Reset(); }
  EstimatorHistory History() const override { return prior_.History(); }
  void RestoreHistory(EstimatorHistory history) override { prior_.Restore(std::move(history)); }
  StatusOr<DynamicProbabilitiesPerPoint> Estimate(const DynamicsFrame& frame) override {
    times_ = {};
    StatusOr<RangeImage> image = TimedProjection(frame, image_config_, &times_);
    if (!image.ok()) return image.status();
    std::vector<float> m;
    if (three_class_) m = TimedMotion(prior_, frame, *image, &times_);
    StatusOr<std::vector<float>> p = core_.PerPoint(frame, *image, m, &times_);
    if (!p.ok()) return p.status();
    const size_t k = static_cast<size_t>(core_.num_classes());
    DynamicProbabilitiesPerPoint out(frame.points_sensor.size());
    for (size_t i = 0; i < out.size(); ++i) {
      const float* q = p->data() + i * k;
      out[i] = DynamicProbabilities::Normalized(q[0], q[1], k > 2 ? q[2] : 0.f);
    }
    return out;
  }

 private:
  std::string name_;
  RangeImageConfig image_config_;
  ForestCore core_;
  bool three_class_;
  MotionPrior prior_;
};

class Combined final : public DynamicsEstimator {
 public:
  Combined(PointClassifier classifier, const DynamicsConfig& c)
      : image_config_(c.image), core_(std::move(classifier), c, false), prior_(c.motion, c.image) {}
  std::string Name() const override { return kCombinedEstimator; }
  void Reset() override { prior_.Reset(); }
  EstimatorHistory History() const override { return prior_.History(); }
  void RestoreHistory(EstimatorHistory history) override { prior_.Restore(std::move(history)); }
  StatusOr<DynamicProbabilitiesPerPoint> Estimate(const DynamicsFrame& frame) override {
    times_ = {};
    StatusOr<RangeImage> image = TimedProjection(frame, image_config_, &times_);
    if (!image.ok()) return image.status();
    const std::vector<float> m = TimedMotion(prior_, frame, *image, &times_);
    StatusOr<std::vector<float>> p = core_.PerPoint(frame, *image, {}, &times_);
    if (!p.ok()) return p.status();
    DynamicProbabilitiesPerPoint out(frame.points_sensor.size(), DynamicProbabilities::Certain(DynamicType::kStatic));
    for (size_t i = 0; i < out.size(); ++i) {
      const int32_t px = image->pixel_of_point[i];
      if (px < 0) continue;
      const float f = (*p)[i * 2 + 1];
      const float s = m[static_cast<size_t>(px)];
      // The mean of the forest's {1 - f, f, 0} and the motion prior's {1 - s, 0, s}.
      out[i] = DynamicProbabilities::Normalized(1.f - 0.5f * (f + s), 0.5f * f, 0.5f * s);
    }
    return out;
  }

 private:
  RangeImageConfig image_config_;
  ForestCore core_;
  MotionPrior prior_;
};

// Whether a CNN trained on `model` images can take the sensor's: the same columns and field of
// view, and the model's rows or a whole fraction of them (an HDL-32 or VLP-16 style sensor shown
// to a CNN trained on HDL-64 images, each row repeated). Otherwise the model's own geometry is
// projected.
// Returns the model rows per sensor row, or 0 when the model cannot take the sensor's image.
int ModelRowsPerSensorRow(const RangeImageConfig& sensor, const RangeImageConfig& model) {
  const bool takes = sensor.width == model.width && sensor.fov_up_deg == model.fov_up_deg &&
                     sensor.fov_down_deg == model.fov_down_deg && sensor.height <= model.height &&
                     model.height % sensor.height == 0;
  return takes ? model.height / sensor.height : 0;
}

class Cnn final : public DynamicsEstimator {
 public:
  Cnn(CnnModel model, const DynamicsConfig& c)
      : model_(std::move(model)),
        row_repeat_(std::max(ModelRowsPerSensorRow(c.image, model_.info().image), 1)),
        image_config_(ModelRowsPerSensorRow(c.image, model_.info().image) > 0 ? c.image : model_.info().image),
        prior_(c.motion, image_config_) {}
  std::string Name() const override { return kCnnEstimator; }
  void Reset() override { prior_.Reset(); }
  EstimatorHistory History() const override { return prior_.History(); }
  void RestoreHistory(EstimatorHistory history) override { prior_.Restore(std::move(history)); }
  StatusOr<DynamicProbabilitiesPerPoint> Estimate(const DynamicsFrame& frame) override {
    times_ = {};
    StatusOr<RangeImage> image = TimedProjection(frame, image_config_, &times_);
    if (!image.ok()) return image.status();
    std::vector<float> m;
    if (model_.info().uses_motion_prior()) m = TimedMotion(prior_, frame, *image, &times_);
    if (row_repeat_ > 1) {
      // Each sensor row shown as row_repeat_ model rows; a point takes the first copy's output.
      *image = RepeatRows(*image, row_repeat_);
      if (!m.empty()) m = RepeatRows(m, image_config_.height, image_config_.width, row_repeat_);
    }
    const auto t0 = Clock::now();
    StatusOr<std::vector<float>> p = model_.PredictPixels(*image, m);
    if (!p.ok()) return p.status();
    times_.inference_ms = MsSince(t0);
    const auto t1 = Clock::now();
    DynamicProbabilitiesPerPoint out = BackProjectProbabilities(*image, *p, model_.info().num_classes);
    times_.back_projection_ms = MsSince(t1);
    return out;
  }

 private:
  CnnModel model_;
  int row_repeat_;
  RangeImageConfig image_config_;
  MotionPrior prior_;
};

}  // namespace

std::vector<std::string> DynamicsEstimatorNames() {
  return {kAllStaticEstimator, kDiffSeqEstimator, kForestEstimator, kForest3ClassEstimator, kCombinedEstimator,
          kCnnEstimator};
}

StatusOr<std::unique_ptr<DynamicsEstimator>> MakeClassifierEstimator(PointClassifier classifier,
                                                                     const DynamicsConfig& config,
                                                                     const std::string& name) {
  MAPSERVER_RETURN_IF_ERROR(config.Validate());
  const int dims = classifier.dims();
  if (dims != kNumPointFeatures && dims != kNumPointFeaturesWithMotion) {
    return InvalidArgumentError("classifier: expected " + std::to_string(kNumPointFeatures) + " or " +
                                std::to_string(kNumPointFeaturesWithMotion) + " features, got " + std::to_string(dims));
  }
  const bool three = dims == kNumPointFeaturesWithMotion;
  return std::unique_ptr<DynamicsEstimator>(std::make_unique<Forest>(std::move(classifier), config, three, name));
}

std::string CnnModelPathFor(const std::string& model_dir, const RangeImageConfig& image) {
  return PerSensorModelPath(model_dir, "cnn", ".onnx", image.height);
}

std::string ForestModelPathFor(const std::string& model_dir, int num_classes, const RangeImageConfig& image) {
  return PerSensorModelPath(model_dir, num_classes == 3 ? "forest_3class" : "forest_2class", ".yml.gz", image.height);
}

std::string DynamicsConfig::ResolvedModelDir() const {
  return model_dir.empty() ? std::string(MAPSERVER_DEFAULT_MODEL_DIR) + "/dynamics" : model_dir;
}

Status DynamicsConfig::Validate() const {
  const std::vector<std::string> names = DynamicsEstimatorNames();
  if (std::find(names.begin(), names.end(), estimator) == names.end()) {
    std::string list;
    for (const std::string& n : names) list += (list.empty() ? "" : ", ") + n;
    return InvalidArgumentError("dynamics.estimator: unknown \"" + estimator + "\" (expected one of " + list + ")");
  }
  MAPSERVER_RETURN_IF_ERROR(image.Validate());
  MAPSERVER_RETURN_IF_ERROR(motion.Validate());
  MAPSERVER_RETURN_IF_ERROR(features.Validate());
  return Status::Ok();
}

StatusOr<std::unique_ptr<DynamicsEstimator>> MakeDynamicsEstimator(const DynamicsConfig& c) {
  MAPSERVER_RETURN_IF_ERROR(c.Validate());
  const std::string dir = c.ResolvedModelDir();
  if (c.estimator == kAllStaticEstimator) return std::unique_ptr<DynamicsEstimator>(std::make_unique<AllStatic>());
  if (c.estimator == kDiffSeqEstimator) return std::unique_ptr<DynamicsEstimator>(std::make_unique<DiffSeq>(c));
  if (c.estimator == kCnnEstimator) {
    CnnModel::Options options;
    options.fuse_output_tail = c.cnn_output_block_in_cpp;
    const std::string path = CnnModelPathFor(dir, c.image);
    StatusOr<CnnModel> model = CnnModel::Load(path, options);
    if (!model.ok()) return model.status();
    const RangeImageConfig& trained = model->info().image;
    if (path != dir + "/" + kCnnModelFile &&
        (trained.height != c.image.height || trained.width != c.image.width ||
         trained.fov_up_deg != c.image.fov_up_deg || trained.fov_down_deg != c.image.fov_down_deg)) {
      return InvalidArgumentError(path + ": trained for a " + std::to_string(trained.height) + " x " +
                                  std::to_string(trained.width) + " range image, the sensor's " +
                                  "(dynamics.range_image) is " + std::to_string(c.image.height) + " x " +
                                  std::to_string(c.image.width) + " or has another field of view");
    }
    return std::unique_ptr<DynamicsEstimator>(std::make_unique<Cnn>(std::move(*model), c));
  }
  const bool three = c.estimator == kForest3ClassEstimator;
  const std::string forest_path = ForestModelPathFor(dir, three ? 3 : 2, c.image);
  StatusOr<PointClassifier> forest = PointClassifier::Load(forest_path);
  if (!forest.ok()) return forest.status();
  if (c.estimator == kCombinedEstimator) {
    if (forest->num_classes() != 2) return InvalidArgumentError(forest_path + ": expected a 2-class model");
    return std::unique_ptr<DynamicsEstimator>(std::make_unique<Combined>(std::move(*forest), c));
  }
  return std::unique_ptr<DynamicsEstimator>(std::make_unique<Forest>(std::move(*forest), c, three));
}

}  // namespace mapserver::dynamics
