#include "server/core/localization/road_classifier.h"

#include <opencv2/core.hpp>
#include <opencv2/ml.hpp>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <system_error>
#include <utility>

#include "common/model_files.h"

namespace mapserver::localization {

namespace {

constexpr const char* kHeaderKey = "mapserver_road_classifier";
constexpr int kFormatVersion = 1;

// p = 1 / (1 + exp(a * f + b)) of the boosted sum f.
struct Calibration {
  double a = -2.0;
  double b = 0.0;
  float Apply(double f) const {
    const double z = a * f + b;
    return static_cast<float>(z >= 0.0 ? std::exp(-z) / (1.0 + std::exp(-z)) : 1.0 / (1.0 + std::exp(z)));
  }
};

Status FromCv(const std::string& what, const cv::Exception& e) {
  return InternalError(what + ": OpenCV: " + e.what());
}

}  // namespace

struct RoadClassifier::Impl {
  RoadGridOptions grid;
  Calibration calibration;
  int weak_count = 0;
  cv::Ptr<cv::ml::Boost> boost;

  std::vector<float> Predict(std::span<const float> features) const {
    const size_t rows = features.size() / kNumRoadFeatures;
    std::vector<float> out(rows);
    if (rows == 0) return out;
    // cv::Mat over the caller's rows without a copy (predict does not write to its input).
    const cv::Mat samples(static_cast<int>(rows), kNumRoadFeatures, CV_32F, const_cast<float*>(features.data()));
    cv::Mat raw;
    boost->predict(samples, raw, cv::ml::DTrees::PREDICT_SUM);
    for (size_t r = 0; r < rows; ++r) out[r] = calibration.Apply(static_cast<double>(raw.at<float>(static_cast<int>(r))));
    return out;
  }
};

RoadClassifier::RoadClassifier(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
RoadClassifier::~RoadClassifier() = default;
RoadClassifier::RoadClassifier(RoadClassifier&&) noexcept = default;
RoadClassifier& RoadClassifier::operator=(RoadClassifier&&) noexcept = default;

Status RoadBoostOptions::Validate() const {
  if (weak_count < 1 || weak_count > 5000) return InvalidArgumentError("weak_count: must be in [1, 5000]");
  if (max_depth < 1 || max_depth > 20) return InvalidArgumentError("max_depth: must be in [1, 20]");
  if (!(weight_trim_rate >= 0.0 && weight_trim_rate <= 1.0)) {
    return InvalidArgumentError("weight_trim_rate: must be in [0, 1]");
  }
  if (min_samples_per_leaf < 1) return InvalidArgumentError("min_samples_per_leaf: must be >= 1");
  return Status::Ok();
}

StatusOr<RoadClassifier> RoadClassifier::Train(std::span<const float> features, std::span<const uint8_t> is_road,
                                               const RoadGridOptions& grid, const RoadBoostOptions& options) {
  MAPSERVER_RETURN_IF_ERROR(grid.Validate());
  MAPSERVER_RETURN_IF_ERROR(options.Validate());
  const size_t rows = is_road.size();
  if (features.size() != rows * kNumRoadFeatures) {
    return InvalidArgumentError("features: " + std::to_string(features.size()) + " values for " +
                                std::to_string(rows) + " labels x " + std::to_string(kNumRoadFeatures) + " features");
  }
  size_t n_road = 0;
  for (const uint8_t v : is_road) {
    if (v > 1) return InvalidArgumentError("is_road: values must be 0 or 1");
    n_road += v;
  }
  if (n_road == 0 || n_road == rows) {
    return InvalidArgumentError("is_road: both classes need rows (" + std::to_string(n_road) + " road of " +
                                std::to_string(rows) + ")");
  }
  for (const float v : features) {
    if (!std::isfinite(v)) return InvalidArgumentError("features: non-finite value");
  }
  auto impl = std::make_unique<Impl>();
  impl->grid = grid;
  impl->weak_count = options.weak_count;
  try {
    const cv::Mat samples(static_cast<int>(rows), kNumRoadFeatures, CV_32F, const_cast<float*>(features.data()));
    cv::Mat responses(static_cast<int>(rows), 1, CV_32S);
    for (size_t r = 0; r < rows; ++r) responses.at<int>(static_cast<int>(r)) = is_road[r];
    impl->boost = cv::ml::Boost::create();
    impl->boost->setBoostType(cv::ml::Boost::REAL);
    impl->boost->setWeakCount(options.weak_count);
    impl->boost->setMaxDepth(options.max_depth);
    impl->boost->setWeightTrimRate(options.weight_trim_rate);
    impl->boost->setMinSampleCount(options.min_samples_per_leaf);
    impl->boost->setUseSurrogates(false);
    impl->boost->setCVFolds(0);
    // Integer responses make the output categorical (2 classes).
    if (!impl->boost->train(cv::ml::TrainData::create(samples, cv::ml::ROW_SAMPLE, responses))) {
      return InternalError("train: OpenCV Boost did not train");
    }
    cv::Mat raw;
    impl->boost->predict(samples, raw, cv::ml::DTrees::PREDICT_SUM);
    std::vector<double> f(rows);
    for (size_t r = 0; r < rows; ++r) f[r] = static_cast<double>(raw.at<float>(static_cast<int>(r)));
    // Which class a positive sum stands for, from OpenCV's own decisions on the training rows.
    cv::Mat decided;
    impl->boost->predict(samples, decided);
    size_t road_when_positive = 0, road_when_negative = 0;
    for (size_t r = 0; r < rows; ++r) {
      const bool road = decided.at<float>(static_cast<int>(r)) > 0.5f;
      if (f[r] > 0.0) road_when_positive += road ? 1 : 0;
      if (f[r] <= 0.0) road_when_negative += road ? 1 : 0;
    }
    const bool positive_is_road = road_when_positive >= road_when_negative;
    impl->calibration = {positive_is_road ? -2.0 : 2.0, 0.0};
  } catch (const cv::Exception& e) {
    return FromCv("train", e);
  }
  return RoadClassifier(std::move(impl));
}

Status RoadClassifier::Save(const std::string& path) const {
  try {
    cv::FileStorage fs(path, cv::FileStorage::WRITE);
    if (!fs.isOpened()) return InvalidArgumentError("path: cannot write '" + path + "'");
    fs << kHeaderKey << "{";
    fs << "format_version" << kFormatVersion;
    fs << "num_features" << kNumRoadFeatures;
    fs << "feature_names" << "[";
    for (const char* name : kRoadFeatureNames) fs << name;
    fs << "]";
    fs << "cell_size_m" << impl_->grid.cell_size_m;
    fs << "max_range_m" << impl_->grid.max_range_m;
    fs << "min_range_m" << impl_->grid.min_range_m;
    fs << "min_points_per_cell" << impl_->grid.min_points_per_cell;
    fs << "weak_count" << impl_->weak_count;
    fs << "calibration_a" << impl_->calibration.a;
    fs << "calibration_b" << impl_->calibration.b;
    fs << "}";
    fs << "boost" << "{";
    impl_->boost->write(fs);
    fs << "}";
    fs.release();
  } catch (const cv::Exception& e) {
    return FromCv("save '" + path + "'", e);
  }
  return Status::Ok();
}

StatusOr<RoadClassifier> RoadClassifier::Load(const std::string& path) {
  const std::string where = "road model '" + path + "'";
  auto impl = std::make_unique<Impl>();
  std::error_code ec;
  // Checked first so that OpenCV does not log its own error for a missing file.
  if (!std::filesystem::is_regular_file(path, ec)) return NotFoundError(where + ": no such file");
  try {
    cv::FileStorage fs;
    if (!fs.open(path, cv::FileStorage::READ)) return NotFoundError(where + ": cannot be opened");
    const cv::FileNode h = fs[kHeaderKey];
    if (h.empty() || !h.isMap()) return InvalidArgumentError(where + ": no " + kHeaderKey + " header");
    if (static_cast<int>(h["format_version"]) != kFormatVersion) {
      return InvalidArgumentError(where + ": format_version " + std::to_string(static_cast<int>(h["format_version"])) +
                                  ", expected " + std::to_string(kFormatVersion));
    }
    if (static_cast<int>(h["num_features"]) != kNumRoadFeatures) {
      return InvalidArgumentError(where + ": num_features " + std::to_string(static_cast<int>(h["num_features"])) +
                                  ", this build computes " + std::to_string(kNumRoadFeatures));
    }
    impl->grid.cell_size_m = static_cast<double>(h["cell_size_m"]);
    impl->grid.max_range_m = static_cast<double>(h["max_range_m"]);
    impl->grid.min_range_m = static_cast<double>(h["min_range_m"]);
    impl->grid.min_points_per_cell = static_cast<int>(h["min_points_per_cell"]);
    impl->weak_count = static_cast<int>(h["weak_count"]);
    const Status grid_ok = impl->grid.Validate();
    if (!grid_ok.ok()) return InvalidArgumentError(where + ": " + grid_ok.message());
    impl->calibration.a = static_cast<double>(h["calibration_a"]);
    impl->calibration.b = static_cast<double>(h["calibration_b"]);
    if (!std::isfinite(impl->calibration.a) || !std::isfinite(impl->calibration.b)) {
      return InvalidArgumentError(where + ": calibration is not finite");
    }
    const cv::FileNode node = fs["boost"];
    if (node.empty() || !node.isMap()) return InvalidArgumentError(where + ": boost: missing");
    impl->boost = cv::ml::Boost::create();
    impl->boost->read(node);
    if (!impl->boost->isTrained()) return InvalidArgumentError(where + ": boost: not a trained model");
    if (impl->boost->getVarCount() != kNumRoadFeatures) {
      return InvalidArgumentError(where + ": boost: " + std::to_string(impl->boost->getVarCount()) + " variables");
    }
  } catch (const cv::Exception& e) {
    return InvalidArgumentError(where + ": not a readable road model (OpenCV: " + e.what() + ")");
  }
  return RoadClassifier(std::move(impl));
}

std::vector<float> RoadClassifier::PredictRoadProbability(std::span<const float> features) const {
  if (features.size() % kNumRoadFeatures != 0) return {};
  return impl_->Predict(features);
}

StatusOr<ClassifiedGrid> RoadClassifier::Classify(std::span<const PointXYZI> points_sensor,
                                                  const Transform3d& T_base_sensor, double timestamp_s) const {
  StatusOr<RoadFeatureGrid> grid = ComputeRoadFeatures(points_sensor, T_base_sensor, impl_->grid);
  if (!grid.ok()) return grid.status();
  std::vector<float> rows;
  rows.reserve(grid->cells.size() * kNumRoadFeatures);
  for (const RoadCellFeatures& c : grid->cells) rows.insert(rows.end(), c.values.begin(), c.values.end());
  const std::vector<float> p = impl_->Predict(rows);
  ClassifiedGrid out;
  out.cell_size_m = grid->cell_size_m;
  out.timestamp_s = timestamp_s;
  out.cells.reserve(grid->cells.size());
  for (size_t i = 0; i < grid->cells.size(); ++i) out.cells.push_back({grid->cells[i].center_base, p[i]});
  return out;
}

const RoadGridOptions& RoadClassifier::grid_options() const { return impl_->grid; }
int RoadClassifier::weak_count() const { return impl_->weak_count; }

std::string RoadModelPathFor(const std::string& model_dir, int sensor_rows) {
  return PerSensorModelPath(model_dir, "road_boost", ".yml.gz", sensor_rows);
}

Transform3d KittiTBaseVelodyne() {
  Transform3d T = Transform3d::Identity();
  T.translation() = Eigen::Vector3d(0.0, 0.0, 1.73);
  return T;
}

}  // namespace mapserver::localization
