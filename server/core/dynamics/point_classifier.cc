#include "server/core/dynamics/point_classifier.h"

#include <algorithm>
#include <cmath>
#include <numeric>
#include <opencv2/core.hpp>
#include <opencv2/ml.hpp>
#include <random>
#include <string>

namespace mapserver::dynamics {
namespace {

constexpr int kFormatVersion = 1;
constexpr const char* kHeaderKey = "mapserver_point_classifier";
constexpr int kMaxClasses = 16;

// p = 1 / (1 + exp(-(a * raw + b))) of one binary model's raw output (Platt scaling).
struct Logistic {
  double a = 1.0;
  double b = 0.0;
  double operator()(double raw) const {
    const double z = std::clamp(a * raw + b, -60.0, 60.0);
    return 1.0 / (1.0 + std::exp(-z));
  }
};

// Platt's fit: Newton's method on the log-likelihood with his smoothed targets, which keep the
// parameters finite on separable data.
Logistic FitLogistic(const std::vector<double>& raw, const std::vector<uint8_t>& positive) {
  double n_pos = 0, n_neg = 0;
  for (const uint8_t p : positive) (p ? n_pos : n_neg) += 1.0;
  const double t_pos = (n_pos + 1.0) / (n_pos + 2.0), t_neg = 1.0 / (n_neg + 2.0);
  Logistic f{1.0, 0.0};
  for (int iter = 0; iter < 50; ++iter) {
    double ga = 0, gb = 0, haa = 1e-9, hab = 0, hbb = 1e-9;
    for (size_t i = 0; i < raw.size(); ++i) {
      const double p = f(raw[i]);
      const double t = positive[i] ? t_pos : t_neg;
      const double w = std::max(p * (1.0 - p), 1e-12);
      ga += (p - t) * raw[i];
      gb += p - t;
      haa += w * raw[i] * raw[i];
      hab += w * raw[i];
      hbb += w;
    }
    const double det = haa * hbb - hab * hab;
    if (!(std::abs(det) > 1e-300)) break;
    const double da = (hbb * ga - hab * gb) / det, db = (haa * gb - hab * ga) / det;
    f.a -= da;
    f.b -= db;
    if (!std::isfinite(f.a) || !std::isfinite(f.b)) return Logistic{1.0, 0.0};
    if (std::abs(da) + std::abs(db) < 1e-9) break;
  }
  return f;
}

// One tree node of the flattened forest; feature < 0 marks a leaf voting for `vote_class`.
struct FlatNode {
  int32_t feature = -1;
  float threshold = 0.f;
  int32_t left = -1;
  int32_t right = -1;
  int32_t vote_class = 0;
};

Status FromCvException(const char* what, const cv::Exception& e) {
  return InternalError(std::string(what) + ": OpenCV: " + e.what());
}

StatusOr<ClassifierKind> KindFromName(const std::string& name) {
  for (const ClassifierKind k : {ClassifierKind::kRandomForest, ClassifierKind::kBoosting, ClassifierKind::kSvm}) {
    if (name == ClassifierKindName(k)) return k;
  }
  return InvalidArgumentError("kind: '" + name + "' is not forest, boosting or svm");
}

int NumBinaryModels(ClassifierKind kind, int num_classes) {
  if (kind == ClassifierKind::kRandomForest) return 1;
  return num_classes == 2 ? 1 : num_classes;
}

}  // namespace

struct PointClassifier::Impl {
  ClassifierKind kind = ClassifierKind::kRandomForest;
  int dims = 0;
  int num_classes = 0;
  std::vector<cv::Ptr<cv::ml::StatModel>> models;  // forest: 1; else one per binary problem
  std::vector<Logistic> calibration;              // per binary model
  std::vector<float> feature_mean, feature_inv_std;  // SVM input standardisation
  std::vector<FlatNode> nodes;                     // forest, flattened
  std::vector<int32_t> roots;

  Status FlattenForest();
  cv::Mat Standardised(std::span<const float> features, int rows) const;
  std::vector<double> RawOutputs(size_t model, const cv::Mat& samples) const;
  void PredictForest(std::span<const float> features, int rows, std::vector<float>* out) const;
  void PredictBinaryModels(std::span<const float> features, int rows, std::vector<float>* out) const;
};

const char* ClassifierKindName(ClassifierKind kind) {
  switch (kind) {
    case ClassifierKind::kRandomForest: return "forest";
    case ClassifierKind::kBoosting: return "boosting";
    case ClassifierKind::kSvm: return "svm";
  }
  return "unknown";
}

Status ClassifierTrainOptions::Validate() const {
  const auto bad = [](const char* name, const std::string& want) {
    return InvalidArgumentError(std::string("classifier.") + name + ": expected " + want);
  };
  if (num_trees < 1 || num_trees > 10000) return bad("num_trees", "1..10000");
  if (max_depth < 1 || max_depth > 64) return bad("max_depth", "1..64");
  if (min_samples_per_leaf < 1) return bad("min_samples_per_leaf", ">= 1");
  if (samples_per_class < 1) return bad("samples_per_class", ">= 1");
  if (!(svm_c > 0.0) || !std::isfinite(svm_c)) return bad("svm_c", "a finite value > 0");
  if (!(svm_gamma >= 0.0) || !std::isfinite(svm_gamma)) return bad("svm_gamma", "a finite value >= 0");
  return Status::Ok();
}

std::vector<size_t> ClassBalancedSample(std::span<const int> labels, int num_classes, size_t samples_per_class,
                                        uint64_t seed) {
  if (num_classes <= 0) return {};
  std::vector<std::vector<size_t>> rows_of_class(static_cast<size_t>(num_classes));
  for (size_t i = 0; i < labels.size(); ++i) {
    if (labels[i] >= 0 && labels[i] < num_classes) rows_of_class[static_cast<size_t>(labels[i])].push_back(i);
  }
  size_t n = samples_per_class;
  for (const auto& rows : rows_of_class) {
    if (!rows.empty()) n = std::min(n, rows.size());
  }
  std::mt19937_64 rng(seed);
  std::vector<size_t> out;
  for (auto& rows : rows_of_class) {
    if (rows.empty()) continue;
    // Partial Fisher-Yates: the first n entries become a uniform draw without replacement.
    for (size_t i = 0; i < n; ++i) {
      std::uniform_int_distribution<size_t> pick(i, rows.size() - 1);
      std::swap(rows[i], rows[pick(rng)]);
    }
    out.insert(out.end(), rows.begin(), rows.begin() + static_cast<ptrdiff_t>(n));
  }
  return out;
}

PointClassifier::PointClassifier(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
PointClassifier::~PointClassifier() = default;
PointClassifier::PointClassifier(PointClassifier&&) noexcept = default;
PointClassifier& PointClassifier::operator=(PointClassifier&&) noexcept = default;

ClassifierKind PointClassifier::kind() const { return impl_->kind; }
int PointClassifier::dims() const { return impl_->dims; }
int PointClassifier::num_classes() const { return impl_->num_classes; }

Status PointClassifier::Impl::FlattenForest() {
  const auto* forest = dynamic_cast<const cv::ml::RTrees*>(models.front().get());
  if (forest == nullptr) return InternalError("forest: model is not an RTrees");
  const std::vector<int>& cv_roots = forest->getRoots();
  const std::vector<cv::ml::DTrees::Node>& cv_nodes = forest->getNodes();
  const std::vector<cv::ml::DTrees::Split>& cv_splits = forest->getSplits();
  if (cv_roots.empty()) return InvalidArgumentError("forest: no trees");
  nodes.assign(cv_nodes.size(), FlatNode{});
  const int32_t n_nodes = static_cast<int32_t>(cv_nodes.size());
  for (size_t i = 0; i < cv_nodes.size(); ++i) {
    const cv::ml::DTrees::Node& n = cv_nodes[i];
    FlatNode& f = nodes[i];
    if (n.split < 0 || n.left < 0 || n.right < 0) {
      f.vote_class = n.classIdx;
      if (f.vote_class < 0 || f.vote_class >= num_classes) return InvalidArgumentError("forest: leaf class out of range");
      continue;
    }
    if (static_cast<size_t>(n.split) >= cv_splits.size() || n.left >= n_nodes || n.right >= n_nodes) {
      return InvalidArgumentError("forest: node references out of range");
    }
    const cv::ml::DTrees::Split& s = cv_splits[static_cast<size_t>(n.split)];
    if (s.varIdx < 0 || s.varIdx >= dims) return InvalidArgumentError("forest: split variable out of range");
    f.feature = s.varIdx;
    f.threshold = s.c;
    // OpenCV: value <= c goes left; an inversed split swaps the sides.
    f.left = s.inversed ? n.right : n.left;
    f.right = s.inversed ? n.left : n.right;
  }
  roots.clear();
  for (const int r : cv_roots) {
    if (r < 0 || r >= n_nodes) return InvalidArgumentError("forest: root out of range");
    roots.push_back(r);
  }
  return Status::Ok();
}

void PointClassifier::Impl::PredictForest(std::span<const float> features, int rows, std::vector<float>* out) const {
  const size_t d = static_cast<size_t>(dims), k = static_cast<size_t>(num_classes);
  const float inv_trees = 1.f / static_cast<float>(roots.size());
  std::vector<int> votes(k);
  for (size_t r = 0; r < static_cast<size_t>(rows); ++r) {
    const float* x = features.data() + r * d;
    std::fill(votes.begin(), votes.end(), 0);
    for (const int32_t root : roots) {
      const FlatNode* n = &nodes[static_cast<size_t>(root)];
      // At most as many steps as nodes: guards against a corrupt (cyclic) file.
      for (size_t guard = 0; n->feature >= 0 && guard < nodes.size(); ++guard) {
        n = &nodes[static_cast<size_t>(x[n->feature] <= n->threshold ? n->left : n->right)];
      }
      ++votes[static_cast<size_t>(n->vote_class)];
    }
    for (size_t c = 0; c < k; ++c) (*out)[r * k + c] = static_cast<float>(votes[c]) * inv_trees;
  }
}

cv::Mat PointClassifier::Impl::Standardised(std::span<const float> features, int rows) const {
  cv::Mat m(rows, dims, CV_32F);
  const size_t d = static_cast<size_t>(dims);
  const bool standardise = kind == ClassifierKind::kSvm && feature_mean.size() == d;
  for (int r = 0; r < rows; ++r) {
    float* dst = m.ptr<float>(r);
    const float* src = features.data() + static_cast<size_t>(r) * d;
    for (size_t j = 0; j < d; ++j) {
      const float v = std::isfinite(src[j]) ? src[j] : 0.f;
      dst[j] = standardise ? (v - feature_mean[j]) * feature_inv_std[j] : v;
    }
  }
  return m;
}

std::vector<double> PointClassifier::Impl::RawOutputs(size_t model, const cv::Mat& samples) const {
  cv::Mat raw;
  // The calibrated score: the SVM's decision value (RAW_OUTPUT); for boosting the sum of the weak
  // trees' votes (PREDICT_SUM; RAW_OUTPUT would give the class index, 0 or 1).
  const int flags = kind == ClassifierKind::kBoosting ? static_cast<int>(cv::ml::DTrees::PREDICT_SUM)
                                                      : static_cast<int>(cv::ml::StatModel::RAW_OUTPUT);
  models[model]->predict(samples, raw, flags);
  std::vector<double> out(static_cast<size_t>(samples.rows));
  for (int r = 0; r < samples.rows; ++r) out[static_cast<size_t>(r)] = static_cast<double>(raw.at<float>(r, 0));
  return out;
}

void PointClassifier::Impl::PredictBinaryModels(std::span<const float> features, int rows,
                                               std::vector<float>* out) const {
  const cv::Mat samples = Standardised(features, rows);
  const size_t k = static_cast<size_t>(num_classes), n = static_cast<size_t>(rows);
  std::vector<std::vector<double>> p(models.size());
  for (size_t m = 0; m < models.size(); ++m) {
    p[m] = RawOutputs(m, samples);
    for (double& v : p[m]) v = calibration[m](v);
  }
  for (size_t r = 0; r < n; ++r) {
    float* dst = out->data() + r * k;
    if (models.size() == 1) {
      dst[1] = static_cast<float>(p[0][r]);
      dst[0] = 1.f - dst[1];
      continue;
    }
    double sum = 0;
    for (size_t c = 0; c < k; ++c) sum += p[c][r];
    for (size_t c = 0; c < k; ++c) {
      dst[c] = sum > 1e-12 ? static_cast<float>(p[c][r] / sum) : 1.f / static_cast<float>(k);
    }
  }
}

std::vector<float> PointClassifier::PredictProbabilities(std::span<const float> features, int rows) const {
  if (rows < 0 || features.size() != static_cast<size_t>(rows) * static_cast<size_t>(impl_->dims)) return {};
  std::vector<float> out(static_cast<size_t>(rows) * static_cast<size_t>(impl_->num_classes), 0.f);
  if (rows == 0) return out;
  if (impl_->kind == ClassifierKind::kRandomForest) {
    impl_->PredictForest(features, rows, &out);
  } else {
    try {
      impl_->PredictBinaryModels(features, rows, &out);
    } catch (const cv::Exception&) {
      const float u = 1.f / static_cast<float>(impl_->num_classes);
      std::fill(out.begin(), out.end(), u);
    }
  }
  return out;
}

namespace {

Status ValidateTrainingInput(std::span<const float> features, int dims, std::span<const int> labels,
                             int num_classes) {
  if (dims <= 0) return InvalidArgumentError("dims: expected > 0, got " + std::to_string(dims));
  if (num_classes < 2 || num_classes > kMaxClasses) {
    return InvalidArgumentError("num_classes: expected 2.." + std::to_string(kMaxClasses) + ", got " +
                                std::to_string(num_classes));
  }
  if (features.size() != labels.size() * static_cast<size_t>(dims)) {
    return InvalidArgumentError("features: " + std::to_string(features.size()) + " values for " +
                                std::to_string(labels.size()) + " labels of " + std::to_string(dims) + " dims");
  }
  std::vector<size_t> count(static_cast<size_t>(num_classes), 0);
  for (size_t i = 0; i < labels.size(); ++i) {
    if (labels[i] < 0 || labels[i] >= num_classes) {
      return InvalidArgumentError("labels[" + std::to_string(i) + "]: " + std::to_string(labels[i]) +
                                  " is not in [0, " + std::to_string(num_classes) + ")");
    }
    ++count[static_cast<size_t>(labels[i])];
  }
  for (int c = 0; c < num_classes; ++c) {
    if (count[static_cast<size_t>(c)] == 0) {
      return InvalidArgumentError("labels: class " + std::to_string(c) + " has no rows");
    }
  }
  for (size_t i = 0; i < features.size(); ++i) {
    if (!std::isfinite(features[i])) {
      return InvalidArgumentError("features: non-finite value in row " + std::to_string(i / static_cast<size_t>(dims)));
    }
  }
  return Status::Ok();
}

cv::Ptr<cv::ml::StatModel> MakeModel(const ClassifierTrainOptions& o, int dims) {
  switch (o.kind) {
    case ClassifierKind::kRandomForest: {
      auto m = cv::ml::RTrees::create();
      m->setMaxDepth(o.max_depth);
      m->setMinSampleCount(o.min_samples_per_leaf);
      m->setRegressionAccuracy(0.f);
      m->setUseSurrogates(false);
      m->setCVFolds(0);
      m->setCalculateVarImportance(false);
      m->setActiveVarCount(0);  // sqrt(dims)
      m->setTermCriteria(cv::TermCriteria(cv::TermCriteria::MAX_ITER, o.num_trees, 0.0));
      return m;
    }
    case ClassifierKind::kBoosting: {
      auto m = cv::ml::Boost::create();
      m->setBoostType(cv::ml::Boost::REAL);
      m->setWeakCount(o.num_trees);
      m->setMaxDepth(o.max_depth);
      m->setMinSampleCount(o.min_samples_per_leaf);
      m->setUseSurrogates(false);
      m->setCVFolds(0);
      return m;
    }
    case ClassifierKind::kSvm: {
      auto m = cv::ml::SVM::create();
      m->setType(cv::ml::SVM::C_SVC);
      m->setKernel(cv::ml::SVM::RBF);
      m->setC(o.svm_c);
      m->setGamma(o.svm_gamma > 0.0 ? o.svm_gamma : 1.0 / dims);
      m->setTermCriteria(cv::TermCriteria(cv::TermCriteria::MAX_ITER + cv::TermCriteria::EPS, 2000, 1e-3));
      return m;
    }
  }
  return {};
}

void ComputeStandardisation(const cv::Mat& samples, std::vector<float>* mean, std::vector<float>* inv_std) {
  const size_t d = static_cast<size_t>(samples.cols);
  mean->assign(d, 0.f);
  inv_std->assign(d, 1.f);
  if (samples.rows < 1) return;
  for (size_t j = 0; j < d; ++j) {
    double s = 0, ss = 0;
    for (int r = 0; r < samples.rows; ++r) {
      const double v = static_cast<double>(samples.at<float>(r, static_cast<int>(j)));
      s += v;
      ss += v * v;
    }
    const double m = s / samples.rows;
    const double sd = std::sqrt(std::max(0.0, ss / samples.rows - m * m));
    (*mean)[j] = static_cast<float>(m);
    (*inv_std)[j] = sd > 1e-12 ? static_cast<float>(1.0 / sd) : 1.f;
  }
}

}  // namespace

StatusOr<PointClassifier> PointClassifier::Train(std::span<const float> features, int dims,
                                                 std::span<const int> labels, int num_classes,
                                                 const ClassifierTrainOptions& options) {
  MAPSERVER_RETURN_IF_ERROR(options.Validate());
  MAPSERVER_RETURN_IF_ERROR(ValidateTrainingInput(features, dims, labels, num_classes));
  auto impl = std::make_unique<Impl>();
  impl->kind = options.kind;
  impl->dims = dims;
  impl->num_classes = num_classes;

  const std::vector<size_t> rows = ClassBalancedSample(labels, num_classes, options.samples_per_class, options.seed);
  cv::Mat samples(static_cast<int>(rows.size()), dims, CV_32F);
  std::vector<int> sampled_labels(rows.size());
  for (size_t i = 0; i < rows.size(); ++i) {
    std::copy_n(features.data() + rows[i] * static_cast<size_t>(dims), dims, samples.ptr<float>(static_cast<int>(i)));
    sampled_labels[i] = labels[rows[i]];
  }
  try {
    cv::theRNG() = cv::RNG(options.seed);
    if (options.kind == ClassifierKind::kSvm) {
      ComputeStandardisation(samples, &impl->feature_mean, &impl->feature_inv_std);
      samples = impl->Standardised({samples.ptr<float>(0), samples.total()}, samples.rows);
    }
    const int n_models = NumBinaryModels(options.kind, num_classes);
    for (int m = 0; m < n_models; ++m) {
      // Forest: all classes; binary: class 1 vs 0 (2 classes) or class m vs the rest.
      const int positive = num_classes == 2 ? 1 : m;
      cv::Mat responses(samples.rows, 1, CV_32S);
      for (int i = 0; i < samples.rows; ++i) {
        const int label = sampled_labels[static_cast<size_t>(i)];
        responses.at<int>(i, 0) = options.kind == ClassifierKind::kRandomForest ? label : (label == positive ? 1 : 0);
      }
      cv::Ptr<cv::ml::StatModel> model = MakeModel(options, dims);
      if (!model->train(cv::ml::TrainData::create(samples, cv::ml::ROW_SAMPLE, responses))) {
        return InternalError(std::string(ClassifierKindName(options.kind)) + ": training failed");
      }
      impl->models.push_back(model);
      if (options.kind != ClassifierKind::kRandomForest) {
        std::vector<uint8_t> is_positive(static_cast<size_t>(samples.rows));
        for (int i = 0; i < samples.rows; ++i) is_positive[static_cast<size_t>(i)] = responses.at<int>(i, 0) == 1;
        impl->calibration.push_back(FitLogistic(impl->RawOutputs(static_cast<size_t>(m), samples), is_positive));
      }
    }
  } catch (const cv::Exception& e) {
    return FromCvException("train", e);
  }
  if (options.kind == ClassifierKind::kRandomForest) MAPSERVER_RETURN_IF_ERROR(impl->FlattenForest());
  return PointClassifier(std::move(impl));
}

Status PointClassifier::Save(const std::string& path) const {
  try {
    cv::FileStorage fs(path, cv::FileStorage::WRITE);
    if (!fs.isOpened()) return InvalidArgumentError("path: cannot write '" + path + "'");
    fs << kHeaderKey << "{";
    fs << "format_version" << kFormatVersion;
    fs << "kind" << ClassifierKindName(impl_->kind);
    fs << "dims" << impl_->dims;
    fs << "num_classes" << impl_->num_classes;
    fs << "num_models" << static_cast<int>(impl_->models.size());
    fs << "}";
    if (!impl_->feature_mean.empty()) {
      fs << "feature_mean" << cv::Mat(impl_->feature_mean, true).reshape(1, 1);
      fs << "feature_inv_std" << cv::Mat(impl_->feature_inv_std, true).reshape(1, 1);
    }
    if (!impl_->calibration.empty()) {
      cv::Mat calibration(static_cast<int>(impl_->calibration.size()), 2, CV_64F);
      for (size_t m = 0; m < impl_->calibration.size(); ++m) {
        calibration.at<double>(static_cast<int>(m), 0) = impl_->calibration[m].a;
        calibration.at<double>(static_cast<int>(m), 1) = impl_->calibration[m].b;
      }
      fs << "calibration" << calibration;
    }
    for (size_t m = 0; m < impl_->models.size(); ++m) {
      fs << "model_" + std::to_string(m) << "{";
      impl_->models[m]->write(fs);
      fs << "}";
    }
    fs.release();
  } catch (const cv::Exception& e) {
    return FromCvException(("save '" + path + "'").c_str(), e);
  }
  return Status::Ok();
}

namespace {

cv::Ptr<cv::ml::StatModel> EmptyModel(ClassifierKind kind) {
  switch (kind) {
    case ClassifierKind::kRandomForest: return cv::ml::RTrees::create();
    case ClassifierKind::kBoosting: return cv::ml::Boost::create();
    case ClassifierKind::kSvm: return cv::ml::SVM::create();
  }
  return {};
}

struct Header {
  ClassifierKind kind = ClassifierKind::kRandomForest;
  int dims = 0;
  int num_classes = 0;
  int num_models = 0;
};

StatusOr<Header> ReadHeader(const cv::FileStorage& fs, const std::string& where);

// All values of a matrix node (empty matrices and missing nodes: none).
std::vector<double> ReadDoubles(const cv::FileNode& node) {
  cv::Mat m;
  if (!node.empty()) node >> m;
  std::vector<double> out;
  if (m.empty()) return out;
  cv::Mat as_double;
  m.convertTo(as_double, CV_64F);
  as_double = as_double.reshape(1, 1);
  out.reserve(as_double.total());
  for (int i = 0; i < as_double.cols; ++i) out.push_back(as_double.at<double>(0, i));
  return out;
}

std::vector<float> ReadFloats(const cv::FileNode& node) {
  std::vector<float> out;
  for (const double v : ReadDoubles(node)) out.push_back(static_cast<float>(v));
  return out;
}

}  // namespace

StatusOr<PointClassifier> PointClassifier::Load(const std::string& path) {
  auto impl = std::make_unique<Impl>();
  const std::string where = "model file '" + path + "'";
  try {
    cv::FileStorage fs;
    if (!fs.open(path, cv::FileStorage::READ)) return NotFoundError(where + ": cannot be opened");
    const StatusOr<Header> header = ReadHeader(fs, where);
    if (!header.ok()) return header.status();
    impl->kind = header->kind;
    impl->dims = header->dims;
    impl->num_classes = header->num_classes;
    const int n_models = header->num_models;
    impl->feature_mean = ReadFloats(fs["feature_mean"]);
    impl->feature_inv_std = ReadFloats(fs["feature_inv_std"]);
    const std::vector<double> calibration = ReadDoubles(fs["calibration"]);
    const size_t d = static_cast<size_t>(impl->dims);
    if (impl->kind == ClassifierKind::kSvm && (impl->feature_mean.size() != d || impl->feature_inv_std.size() != d)) {
      return InvalidArgumentError(where + ": feature_mean / feature_inv_std: expected " + std::to_string(d) + " values");
    }
    const size_t want_cal = impl->kind == ClassifierKind::kRandomForest ? 0 : static_cast<size_t>(n_models);
    if (calibration.size() != 2 * want_cal) {
      return InvalidArgumentError(where + ": calibration: expected " + std::to_string(2 * want_cal) + " values");
    }
    for (size_t m = 0; m < want_cal; ++m) impl->calibration.push_back({calibration[2 * m], calibration[2 * m + 1]});
    for (int m = 0; m < n_models; ++m) {
      const std::string key = "model_" + std::to_string(m);
      const cv::FileNode node = fs[key];
      if (node.empty() || !node.isMap()) return InvalidArgumentError(where + ": " + key + ": missing");
      cv::Ptr<cv::ml::StatModel> model = EmptyModel(impl->kind);
      if (model.empty()) return InternalError(where + ": no model for the kind");
      model->read(node);
      if (!model->isTrained()) return InvalidArgumentError(where + ": " + key + ": not a trained model");
      if (model->getVarCount() != impl->dims) {
        return InvalidArgumentError(where + ": " + key + ": has " + std::to_string(model->getVarCount()) +
                                    " variables, header says dims " + std::to_string(impl->dims));
      }
      impl->models.push_back(model);
    }
  } catch (const cv::Exception& e) {
    return InvalidArgumentError(where + ": not a readable point classifier file (OpenCV: " + e.what() + ")");
  }
  if (impl->kind == ClassifierKind::kRandomForest) {
    const Status s = impl->FlattenForest();
    if (!s.ok()) return InvalidArgumentError(where + ": " + s.message());
  }
  return PointClassifier(std::move(impl));
}

namespace {

StatusOr<Header> ReadHeader(const cv::FileStorage& fs, const std::string& where) {
  const cv::FileNode node = fs[kHeaderKey];
  if (node.empty() || !node.isMap()) {
    return InvalidArgumentError(where + ": not a point classifier (no '" + std::string(kHeaderKey) + "' header)");
  }
  const int version = static_cast<int>(node["format_version"]);
  if (version != kFormatVersion) {
    return InvalidArgumentError(where + ": format_version " + std::to_string(version) + " is not " +
                                std::to_string(kFormatVersion));
  }
  const StatusOr<ClassifierKind> kind = KindFromName(static_cast<std::string>(node["kind"]));
  if (!kind.ok()) return InvalidArgumentError(where + ": " + kind.status().message());
  Header h;
  h.kind = *kind;
  h.dims = static_cast<int>(node["dims"]);
  h.num_classes = static_cast<int>(node["num_classes"]);
  h.num_models = static_cast<int>(node["num_models"]);
  if (h.dims <= 0 || h.dims > 4096) return InvalidArgumentError(where + ": dims: expected 1..4096");
  if (h.num_classes < 2 || h.num_classes > kMaxClasses) {
    return InvalidArgumentError(where + ": num_classes: expected 2.." + std::to_string(kMaxClasses));
  }
  if (h.num_models != NumBinaryModels(h.kind, h.num_classes)) {
    return InvalidArgumentError(where + ": num_models: " + std::to_string(h.num_models) + " does not fit kind " +
                                ClassifierKindName(h.kind) + " with " + std::to_string(h.num_classes) + " classes");
  }
  return h;
}

}  // namespace

}  // namespace mapserver::dynamics
