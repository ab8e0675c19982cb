#include "server/core/dynamics/point_classifier.h"

#include <gtest/gtest.h>

#include <cmath>
#include <random>
#include <set>

#include "server/core/dynamics/features.h"
#include "tests/testdata/testdata.h"

namespace mapserver::dynamics {
namespace {

// A separable synthetic problem: `num_classes` Gaussian blobs in `dims` dimensions, far apart in
// the first two, noise elsewhere; the class counts are unbalanced on purpose (class c: n >> c).
struct Synthetic {
  int dims = 0;
  std::vector<float> features;
  std::vector<int> labels;
};

Synthetic Blobs(int num_classes, int dims, int n, uint64_t seed) {
  Synthetic s;
  s.dims = dims;
  std::mt19937_64 rng(seed);
  std::normal_distribution<float> noise(0.f, 0.3f);
  for (int c = 0; c < num_classes; ++c) {
    const int rows = std::max(20, n >> c);
    for (int i = 0; i < rows; ++i) {
      for (int d = 0; d < dims; ++d) {
        float centre = 0.f;
        if (d == 0) centre = 4.f * static_cast<float>(c);
        if (d == 1) centre = c == 1 ? 4.f : 0.f;
        s.features.push_back(centre + noise(rng));
      }
      s.labels.push_back(c);
    }
  }
  return s;
}

double Accuracy(const PointClassifier& m, const Synthetic& s) {
  const auto p = m.PredictProbabilities(s.features, static_cast<int>(s.labels.size()));
  const size_t k = static_cast<size_t>(m.num_classes());
  size_t right = 0;
  for (size_t r = 0; r < s.labels.size(); ++r) {
    size_t best = 0;
    for (size_t c = 1; c < k; ++c) best = p[r * k + c] > p[r * k + best] ? c : best;
    right += static_cast<int>(best) == s.labels[r];
  }
  return static_cast<double>(right) / static_cast<double>(s.labels.size());
}

void ExpectProbabilities(const std::vector<float>& p, size_t rows, size_t k) {
  ASSERT_EQ(p.size(), rows * k);
  for (size_t r = 0; r < rows; ++r) {
    float sum = 0.f;
    for (size_t c = 0; c < k; ++c) {
      ASSERT_TRUE(std::isfinite(p[r * k + c]));
      ASSERT_GE(p[r * k + c], 0.f);
      ASSERT_LE(p[r * k + c], 1.f);
      sum += p[r * k + c];
    }
    ASSERT_NEAR(sum, 1.f, 1e-5f) << "row " << r;
  }
}

ClassifierTrainOptions Small(ClassifierKind kind) {
  ClassifierTrainOptions o;
  o.kind = kind;
  o.num_trees = kind == ClassifierKind::kBoosting ? 20 : 15;
  o.max_depth = kind == ClassifierKind::kBoosting ? 2 : 8;
  o.samples_per_class = 300;
  return o;
}

class AllKindsTest : public ::testing::TestWithParam<std::tuple<ClassifierKind, int>> {};

TEST_P(AllKindsTest, LearnsASeparableProblemWithProbabilitiesThatSumToOneAndSurviveSaveLoad) {
  const auto [kind, classes] = GetParam();
  const Synthetic train = Blobs(classes, 6, 1200, 7), test = Blobs(classes, 6, 400, 8);
  auto model = PointClassifier::Train(train.features, train.dims, train.labels, classes, Small(kind));
  ASSERT_TRUE(model.ok()) << model.status().ToString();
  EXPECT_EQ(model->kind(), kind);
  EXPECT_EQ(model->dims(), 6);
  EXPECT_EQ(model->num_classes(), classes);
  EXPECT_GT(Accuracy(*model, test), 0.97) << ClassifierKindName(kind);
  const auto p = model->PredictProbabilities(test.features, static_cast<int>(test.labels.size()));
  ExpectProbabilities(p, test.labels.size(), static_cast<size_t>(classes));
  // A confident problem: the true class is clearly preferred, not just barely.
  double mean_true = 0;
  for (size_t r = 0; r < test.labels.size(); ++r) {
    mean_true += static_cast<double>(p[r * static_cast<size_t>(classes) + static_cast<size_t>(test.labels[r])]);
  }
  EXPECT_GT(mean_true / static_cast<double>(test.labels.size()), 0.7);

  testdata::TempDir dir;
  const std::string path = dir.File(std::string(ClassifierKindName(kind)) + ".yml.gz");
  ASSERT_TRUE(model->Save(path).ok());
  auto loaded = PointClassifier::Load(path);
  ASSERT_TRUE(loaded.ok()) << loaded.status().ToString();
  EXPECT_EQ(loaded->kind(), kind);
  EXPECT_EQ(loaded->dims(), 6);
  EXPECT_EQ(loaded->num_classes(), classes);
  const auto q = loaded->PredictProbabilities(test.features, static_cast<int>(test.labels.size()));
  ASSERT_EQ(q.size(), p.size());
  for (size_t i = 0; i < p.size(); ++i) ASSERT_NEAR(q[i], p[i], 1e-6f) << i;
}

INSTANTIATE_TEST_SUITE_P(Kinds, AllKindsTest,
                         ::testing::Combine(::testing::Values(ClassifierKind::kRandomForest, ClassifierKind::kBoosting,
                                                              ClassifierKind::kSvm),
                                            ::testing::Values(2, 3)),
                         [](const auto& param_info) {
                           return std::string(ClassifierKindName(std::get<0>(param_info.param))) +
                                  std::to_string(std::get<1>(param_info.param)) + "class";
                         });

TEST(PointClassifierTest, ForestProbabilitiesAreVoteShares) {
  const Synthetic train = Blobs(2, 4, 500, 3);
  ClassifierTrainOptions o = Small(ClassifierKind::kRandomForest);
  o.num_trees = 8;
  auto model = PointClassifier::Train(train.features, train.dims, train.labels, 2, o);
  ASSERT_TRUE(model.ok());
  const auto p = model->PredictProbabilities(train.features, static_cast<int>(train.labels.size()));
  for (const float v : p) {
    const float votes = v * 8.f;
    ASSERT_NEAR(votes, std::round(votes), 1e-4f);
  }
}

// Boosting's probability comes from the calibrated sum of its weak trees: graded, not the two
// levels a class index would give. Overlapping blobs, so the sums spread.
TEST(PointClassifierTest, BoostingProbabilitiesAreGraded) {
  Synthetic train = Blobs(2, 2, 600, 11), test = Blobs(2, 2, 300, 12);
  for (float& f : train.features) f *= 0.3f;  // centres 1.2 apart, noise 0.09: overlap
  for (float& f : test.features) f *= 0.3f;
  for (Synthetic* s : {&train, &test}) {
    std::mt19937_64 rng(5);
    std::normal_distribution<float> extra(0.f, 0.5f);
    for (float& f : s->features) f += extra(rng);
  }
  auto model = PointClassifier::Train(train.features, train.dims, train.labels, 2, Small(ClassifierKind::kBoosting));
  ASSERT_TRUE(model.ok()) << model.status().ToString();
  const auto p = model->PredictProbabilities(test.features, static_cast<int>(test.labels.size()));
  std::set<float> levels;
  for (size_t r = 0; r < test.labels.size(); ++r) levels.insert(p[r * 2 + 1]);
  EXPECT_GT(levels.size(), 10u);
  EXPECT_GT(Accuracy(*model, test), 0.6);
}

TEST(PointClassifierTest, BadInputsAreInvalidArgumentsNamingTheField) {
  const Synthetic s = Blobs(2, 3, 100, 1);
  const auto expect_bad = [](const StatusOr<PointClassifier>& r, const std::string& field) {
    ASSERT_FALSE(r.ok()) << field;
    EXPECT_EQ(r.status().code(), StatusCode::kInvalidArgument) << field;
    EXPECT_NE(r.status().message().find(field), std::string::npos) << r.status().message();
  };
  const ClassifierTrainOptions o = Small(ClassifierKind::kRandomForest);
  expect_bad(PointClassifier::Train(s.features, 0, s.labels, 2, o), "dims");
  expect_bad(PointClassifier::Train(s.features, 4, s.labels, 2, o), "features");
  expect_bad(PointClassifier::Train(s.features, 3, s.labels, 1, o), "num_classes");
  std::vector<int> bad_labels = s.labels;
  bad_labels[5] = 7;
  expect_bad(PointClassifier::Train(s.features, 3, bad_labels, 2, o), "labels[5]");
  std::vector<int> one_class(s.labels.size(), 0);
  expect_bad(PointClassifier::Train(s.features, 3, one_class, 2, o), "class 1 has no rows");
  std::vector<float> nan_features = s.features;
  nan_features[7] = std::nanf("");
  expect_bad(PointClassifier::Train(nan_features, 3, s.labels, 2, o), "features: non-finite value in row 2");
  ClassifierTrainOptions bad = o;
  bad.num_trees = 0;
  expect_bad(PointClassifier::Train(s.features, 3, s.labels, 2, bad), "num_trees");
  bad = o;
  bad.max_depth = 0;
  expect_bad(PointClassifier::Train(s.features, 3, s.labels, 2, bad), "max_depth");
  bad = o;
  bad.samples_per_class = 0;
  expect_bad(PointClassifier::Train(s.features, 3, s.labels, 2, bad), "samples_per_class");

  auto model = PointClassifier::Train(s.features, 3, s.labels, 2, o);
  ASSERT_TRUE(model.ok());
  EXPECT_TRUE(model->PredictProbabilities(s.features, 5).empty());  // 5 rows need 15 values
}

TEST(PointClassifierTest, LoadingAMissingOrNonModelFileFailsClearly) {
  testdata::TempDir dir;
  auto missing = PointClassifier::Load(dir.File("nothing.yml.gz"));
  ASSERT_FALSE(missing.ok());
  EXPECT_NE(missing.status().message().find("nothing.yml.gz"), std::string::npos);

  ASSERT_TRUE(testdata::WriteFile(dir.File("garbage.yml"), "this is : not [ a model\n\x01\x02").ok());
  auto garbage = PointClassifier::Load(dir.File("garbage.yml"));
  ASSERT_FALSE(garbage.ok());
  EXPECT_EQ(garbage.status().code(), StatusCode::kInvalidArgument);

  // Valid FileStorage YAML, but not ours.
  ASSERT_TRUE(testdata::WriteFile(dir.File("other.yml"), "%YAML:1.0\n---\nwidth: 3\n").ok());
  auto other = PointClassifier::Load(dir.File("other.yml"));
  ASSERT_FALSE(other.ok());
  EXPECT_EQ(other.status().code(), StatusCode::kInvalidArgument);
  EXPECT_NE(other.status().message().find("not a point classifier"), std::string::npos) << other.status().message();

  // Our header with a wrong kind.
  ASSERT_TRUE(testdata::WriteFile(dir.File("kind.yml"),
                                  "%YAML:1.0\n---\nmapserver_point_classifier:\n  format_version: 1\n  kind: tree\n"
                                  "  dims: 34\n  num_classes: 2\n  num_models: 1\n")
                  .ok());
  auto kind = PointClassifier::Load(dir.File("kind.yml"));
  ASSERT_FALSE(kind.ok());
  EXPECT_NE(kind.status().message().find("kind"), std::string::npos) << kind.status().message();

  // A header without its model.
  ASSERT_TRUE(testdata::WriteFile(dir.File("empty.yml"),
                                  "%YAML:1.0\n---\nmapserver_point_classifier:\n  format_version: 1\n  kind: forest\n"
                                  "  dims: 34\n  num_classes: 2\n  num_models: 1\n")
                  .ok());
  auto empty = PointClassifier::Load(dir.File("empty.yml"));
  ASSERT_FALSE(empty.ok());
  EXPECT_NE(empty.status().message().find("model_0"), std::string::npos) << empty.status().message();
}

TEST(ClassBalancedSampleTest, SameRowsPerClassSeededAndWithoutRepeats) {
  std::vector<int> labels;
  for (int i = 0; i < 5000; ++i) labels.push_back(0);
  for (int i = 0; i < 300; ++i) labels.push_back(1);
  for (int i = 0; i < 800; ++i) labels.push_back(2);
  std::shuffle(labels.begin(), labels.end(), std::mt19937(5));
  const auto a = ClassBalancedSample(labels, 3, 1000, 42);
  ASSERT_EQ(a.size(), 900u);  // limited by the 300 rows of class 1
  std::array<int, 3> count{};
  for (const size_t i : a) ++count[static_cast<size_t>(labels[i])];
  EXPECT_EQ(count, (std::array<int, 3>{300, 300, 300}));
  std::vector<size_t> sorted = a;
  std::sort(sorted.begin(), sorted.end());
  EXPECT_EQ(std::adjacent_find(sorted.begin(), sorted.end()), sorted.end());
  EXPECT_EQ(ClassBalancedSample(labels, 3, 1000, 42), a);
  EXPECT_NE(ClassBalancedSample(labels, 3, 1000, 43), a);
  const auto b = ClassBalancedSample(labels, 3, 100, 42);
  ASSERT_EQ(b.size(), 300u);
  count = {};
  for (const size_t i : b) ++count[static_cast<size_t>(labels[i])];
  EXPECT_EQ(count, (std::array<int, 3>{100, 100, 100}));
}

TEST(DefaultModelsTest, TheCommittedForestsLoadWithTheirDims) {
  for (const auto& [file, dims, classes] : {std::tuple{"forest_2class.yml.gz", kNumPointFeatures, 2},
                                            std::tuple{"forest_3class.yml.gz", kNumPointFeaturesWithMotion, 3}}) {
    const std::string path = std::string(MAPSERVER_MODEL_DIR) + "/dynamics/" + file;
    auto model = PointClassifier::Load(path);
    ASSERT_TRUE(model.ok()) << model.status().ToString();
    EXPECT_EQ(model->kind(), ClassifierKind::kRandomForest);
    EXPECT_EQ(model->dims(), dims);
    EXPECT_EQ(model->num_classes(), classes);
    const std::vector<float> zeros(static_cast<size_t>(dims) * 2, 0.f);
    ExpectProbabilities(model->PredictProbabilities(zeros, 2), 2, static_cast<size_t>(classes));
  }
}

}  // namespace
}  // namespace mapserver::dynamics
