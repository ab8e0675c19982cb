// train_dynamics_forest: trains the per-point classifiers of the feature-based dynamics estimator
// (thesis ch. 4.3) on labelled real scans and writes them as <kind>_<N>class.yml.gz.
//
// 2 classes: static vs dynamic (movable or moving) on the 34 features; 3 classes: static /
// movable / moving on the 34 features + the motion prior score (ch. 7.3.1), the prior run over the
// loaded scans in time order. Only labelled points (`LabelledScan::labelled`) whose pixel was
// computed give training rows. The default split trains on scans 0..69 of kitti-tracking-0000;
// scans 70..99 are the evaluation's and must not be trained on.
//
// `--beams 32|16`: the classifiers of a 32- or 16-beam sensor, trained on scans DERIVED from the
// HDL-64 ones by keeping every 2nd / 4th ring (KeepEveryNthRing, as export_cnn_dataset does),
// projected with one row per beam; written as <kind>_<N>class_<beams>rows.yml.gz, the per-sensor
// file the estimator takes for a range image of that many rows (common/model_files.h).
#include <CLI/CLI.hpp>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <string>
#include <vector>

#include "readers/labelled_scans.h"
#include "server/core/dynamics/features.h"
#include "server/core/dynamics/motion_prior.h"
#include "server/core/dynamics/point_classifier.h"
#include "server/core/dynamics/range_image.h"
#include "training/cnn/cnn_dataset.h"
#include "training/map_labels/map_labels.h"

namespace mapserver::training {
namespace {

using dynamics::ClassifierKind;
using dynamics::kNumPointFeatures;
using dynamics::kNumPointFeaturesWithMotion;

struct TrainToolOptions {
  std::string data_dir = std::string(MAPSERVER_DEFAULT_DATA_DIR) + "/kitti-tracking-0000";
  std::string semantic_kitti_dir;
  int first_scan = 0;
  int num_scans = 70;
  std::vector<int> classes{2, 3};
  std::string kind = "forest";
  dynamics::ClassifierTrainOptions train;
  std::string out_dir = std::string(MAPSERVER_MODEL_DIR) + "/dynamics";
  int loader_threads = 2;
  // Labels derived from the map (derive_map_labels) instead of the data set's ground truth.
  std::string labels_dir;
  // Fewer than 64: scans of a sensor with that many beams DERIVED from the HDL-64 scans.
  int beams = 64;
};

double MsSince(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
}

// Every labelled row of the loaded scans: 35 values (34 features + motion prior) and its type.
struct Samples {
  std::vector<float> values;  // rows x 35
  std::vector<int> type;      // DynamicType as int
  size_t rows() const { return type.size(); }
  double features_ms = 0, motion_ms = 0, projection_ms = 0;
  size_t scans = 0, points = 0;
};

StatusOr<std::vector<readers::LabelledScan>> LoadScans(const TrainToolOptions& o) {
  if (o.semantic_kitti_dir.empty()) {
    readers::KittiLoadOptions k;
    k.first_scan = o.first_scan;
    k.num_scans = o.num_scans;
    k.remove_ground = false;
    k.threads = o.loader_threads;
    return readers::LoadKittiTracking(o.data_dir, k);
  }
  auto all = readers::LoadSemanticKitti(o.semantic_kitti_dir);
  if (!all.ok()) return all.status();
  std::vector<readers::LabelledScan> out;
  for (int i = o.first_scan; i < o.first_scan + o.num_scans && i < static_cast<int>(all->size()); ++i) {
    out.push_back(std::move((*all)[static_cast<size_t>(i)]));
  }
  if (out.empty()) return InvalidArgumentError("first-scan: no scans in the selected range");
  return out;
}

Status ExtractSamples(const std::vector<readers::LabelledScan>& scans, const dynamics::RangeImageConfig& image_config,
                      Samples* s) {
  dynamics::MotionPrior prior(dynamics::MotionPriorOptions{}, image_config);
  for (const readers::LabelledScan& scan : scans) {
    auto t0 = std::chrono::steady_clock::now();
    auto image = dynamics::ProjectToRangeImage(scan.points_sensor, image_config);
    if (!image.ok()) return image.status();
    s->projection_ms += MsSince(t0);
    t0 = std::chrono::steady_clock::now();
    dynamics::DynamicsFrame frame{scan.points_sensor, scan.T_map_sensor, scan.has_pose, scan.timestamp_s};
    const std::vector<float> motion =
        dynamics::MotionPrior::PerPoint(*image, prior.ScorePixels(frame, *image));
    s->motion_ms += MsSince(t0);
    t0 = std::chrono::steady_clock::now();
    auto features = dynamics::ComputeFeatures(scan.points_sensor, *image, dynamics::FeatureOptions{});
    if (!features.ok()) return features.status();
    s->features_ms += MsSince(t0);
    const std::vector<float> with_motion = dynamics::AppendPerPointValue(*features, motion);
    for (int r = 0; r < features->rows; ++r) {
      const size_t p = static_cast<size_t>(features->point_of_row[static_cast<size_t>(r)]);
      if (p >= scan.labelled.size() || !scan.labelled[p]) continue;
      const float* row = with_motion.data() + static_cast<size_t>(r) * kNumPointFeaturesWithMotion;
      s->values.insert(s->values.end(), row, row + kNumPointFeaturesWithMotion);
      s->type.push_back(static_cast<int>(scan.truth[p]));
    }
    ++s->scans;
    s->points += scan.points_sensor.size();
  }
  return Status::Ok();
}

// The rows of one task: the first `dims` values and the labels for `num_classes`.
void TaskRows(const Samples& s, int num_classes, std::vector<float>* features, std::vector<int>* labels) {
  const int dims = num_classes == 2 ? kNumPointFeatures : kNumPointFeaturesWithMotion;
  features->clear();
  labels->clear();
  features->reserve(s.rows() * static_cast<size_t>(dims));
  for (size_t r = 0; r < s.rows(); ++r) {
    const float* row = s.values.data() + r * kNumPointFeaturesWithMotion;
    features->insert(features->end(), row, row + dims);
    labels->push_back(num_classes == 2 ? (s.type[r] != 0 ? 1 : 0) : s.type[r]);
  }
}

std::string ClassName(int num_classes, int c) {
  if (num_classes == 2) return c == 0 ? "static" : "dynamic";
  return std::string(DynamicTypeName(static_cast<DynamicType>(c)));
}

// Accuracy and per-class recall of `model` on the rows `subset` (all rows when empty).
void ReportAccuracy(const char* what, const dynamics::PointClassifier& model, const std::vector<float>& features,
                    const std::vector<int>& labels, const std::vector<size_t>& subset) {
  const int dims = model.dims(), k = model.num_classes();
  std::vector<float> x;
  std::vector<int> y;
  if (subset.empty()) {
    x = features;
    y = labels;
  } else {
    for (const size_t i : subset) {
      x.insert(x.end(), features.begin() + static_cast<ptrdiff_t>(i * static_cast<size_t>(dims)),
               features.begin() + static_cast<ptrdiff_t>((i + 1) * static_cast<size_t>(dims)));
      y.push_back(labels[i]);
    }
  }
  const std::vector<float> p = model.PredictProbabilities(x, static_cast<int>(y.size()));
  std::vector<size_t> total(static_cast<size_t>(k), 0), right(static_cast<size_t>(k), 0);
  size_t correct = 0;
  for (size_t r = 0; r < y.size(); ++r) {
    int best = 0;
    for (int c = 1; c < k; ++c) {
      if (p[r * static_cast<size_t>(k) + static_cast<size_t>(c)] > p[r * static_cast<size_t>(k) + static_cast<size_t>(best)]) best = c;
    }
    ++total[static_cast<size_t>(y[r])];
    if (best == y[r]) {
      ++right[static_cast<size_t>(y[r])];
      ++correct;
    }
  }
  std::printf("  %s: %zu rows, accuracy %.4f;", what, y.size(),
              y.empty() ? 0.0 : static_cast<double>(correct) / static_cast<double>(y.size()));
  for (int c = 0; c < k; ++c) {
    const size_t t = total[static_cast<size_t>(c)];
    std::printf(" recall %s %.4f", ClassName(k, c).c_str(),
                t == 0 ? 0.0 : static_cast<double>(right[static_cast<size_t>(c)]) / static_cast<double>(t));
  }
  std::printf("\n");
}

// Wall time on this thread of features + prediction of every computed row of one full scan (the
// per-scan cost of the estimator without projection and motion prior).
Status TimeOneScan(const std::vector<PointXYZI>& points, const dynamics::RangeImageConfig& image_config,
                   const dynamics::PointClassifier& model) {
  auto image = dynamics::ProjectToRangeImage(points, image_config);
  if (!image.ok()) return image.status();
  double best_features_ms = 1e300, best_predict_ms = 1e300;
  for (int rep = 0; rep < 3; ++rep) {
    auto t0 = std::chrono::steady_clock::now();
    auto features = dynamics::ComputeFeatures(points, *image, dynamics::FeatureOptions{});
    if (!features.ok()) return features.status();
    std::vector<float> input;
    if (model.dims() == kNumPointFeaturesWithMotion) {
      input = dynamics::AppendPerPointValue(*features, std::vector<float>(points.size(), 0.f));
    }
    best_features_ms = std::min(best_features_ms, MsSince(t0));
    t0 = std::chrono::steady_clock::now();
    const std::vector<float> p =
        model.PredictProbabilities(input.empty() ? features->values : input, features->rows);
    best_predict_ms = std::min(best_predict_ms, MsSince(t0));
    if (p.empty()) return InternalError("prediction failed");
  }
  std::printf("  one scan (%zu points, best of 3, one thread): features %.1f ms + prediction %.1f ms = %.1f ms\n",
              points.size(), best_features_ms, best_predict_ms, best_features_ms + best_predict_ms);
  return Status::Ok();
}

Status TrainOne(const TrainToolOptions& o, ClassifierKind kind, const Samples& s, int num_classes,
                const std::vector<PointXYZI>& timing_scan, const dynamics::RangeImageConfig& image_config) {
  std::vector<float> features;
  std::vector<int> labels;
  TaskRows(s, num_classes, &features, &labels);
  const int dims = num_classes == 2 ? kNumPointFeatures : kNumPointFeaturesWithMotion;
  std::printf("\n%d classes (%d features):\n  labelled rows per class:", num_classes, dims);
  std::vector<size_t> count(static_cast<size_t>(num_classes), 0);
  for (const int l : labels) ++count[static_cast<size_t>(l)];
  for (int c = 0; c < num_classes; ++c) std::printf(" %s %zu", ClassName(num_classes, c).c_str(), count[static_cast<size_t>(c)]);
  dynamics::ClassifierTrainOptions t = o.train;
  t.kind = kind;
  const std::vector<size_t> sample = dynamics::ClassBalancedSample(labels, num_classes, t.samples_per_class, t.seed);
  std::printf("\n  class-balanced sample: %zu rows per class (seed %llu)\n", sample.size() / static_cast<size_t>(num_classes),
              static_cast<unsigned long long>(t.seed));
  const auto t0 = std::chrono::steady_clock::now();
  auto model = dynamics::PointClassifier::Train(features, dims, labels, num_classes, t);
  if (!model.ok()) return model.status();
  std::printf("  training time: %.1f s\n", MsSince(t0) / 1000.0);
  ReportAccuracy("training-set accuracy (the balanced sample)", *model, features, labels, sample);
  ReportAccuracy("accuracy on all labelled rows of the training scans", *model, features, labels, {});
  MAPSERVER_RETURN_IF_ERROR(TimeOneScan(timing_scan, image_config, *model));
  std::error_code ec;
  std::filesystem::create_directories(o.out_dir, ec);
  const std::string path = o.out_dir + "/" + ClassifierKindName(kind) + "_" + std::to_string(num_classes) + "class" +
                           (o.beams == 64 ? "" : "_" + std::to_string(o.beams) + "rows") + ".yml.gz";
  const auto t1 = std::chrono::steady_clock::now();
  MAPSERVER_RETURN_IF_ERROR(model->Save(path));
  std::printf("  wrote %s (%.2f MB, %.1f s)\n", path.c_str(),
              static_cast<double>(std::filesystem::file_size(path, ec)) / 1e6, MsSince(t1) / 1000.0);
  return Status::Ok();
}

Status Run(const TrainToolOptions& o) {
  ClassifierKind kind = ClassifierKind::kRandomForest;
  if (o.kind == "boosting") kind = ClassifierKind::kBoosting;
  else if (o.kind == "svm") kind = ClassifierKind::kSvm;
  else if (o.kind != "forest") return InvalidArgumentError("kind: expected forest, boosting or svm");
  for (const int c : o.classes) {
    if (c != 2 && c != 3) return InvalidArgumentError("classes: expected 2 and/or 3");
  }
  if (o.first_scan < 0 || o.num_scans < 1) return InvalidArgumentError("first-scan / num-scans: expected >= 0 / >= 1");
  MAPSERVER_RETURN_IF_ERROR(o.train.Validate());
  const StatusOr<int> rows_per_beam = dynamics::Hdl64RowsPerBeam(o.beams);
  if (!rows_per_beam.ok()) return InvalidArgumentError("--" + rows_per_beam.status().message());
  const std::string source = o.semantic_kitti_dir.empty() ? o.data_dir : o.semantic_kitti_dir;
  std::printf("train_dynamics_forest: %s, scans %d..%d, kind %s, trees %d, depth %d, min samples %d, "
              "samples per class %zu, seed %llu\n",
              source.c_str(), o.first_scan, o.first_scan + o.num_scans - 1, o.kind.c_str(), o.train.num_trees,
              o.train.max_depth, o.train.min_samples_per_leaf, o.train.samples_per_class,
              static_cast<unsigned long long>(o.train.seed));
  auto t0 = std::chrono::steady_clock::now();
  auto scans = LoadScans(o);
  if (!scans.ok()) return scans.status();
  if (!o.labels_dir.empty()) MAPSERVER_RETURN_IF_ERROR(ApplyMapLabels(o.labels_dir, *scans));
  std::printf("loaded %zu scans in %.1f s\n", scans->size(), MsSince(t0) / 1000.0);
  dynamics::RangeImageConfig image_config;
  if (*rows_per_beam > 1) {
    for (readers::LabelledScan& scan : *scans) scan = KeepEveryNthRing(scan, *rows_per_beam, image_config);
    image_config.height = o.beams;
    std::printf("DERIVED %d-beam scans: every %d-th ring of the HDL-64 kept, %d image rows\n", o.beams, *rows_per_beam,
                o.beams);
  }
  Samples s;
  t0 = std::chrono::steady_clock::now();
  MAPSERVER_RETURN_IF_ERROR(ExtractSamples(*scans, image_config, &s));
  const double n = static_cast<double>(std::max<size_t>(s.scans, 1));
  std::printf("features of %zu scans (%.0f points per scan) in %.1f s: per scan projection %.1f ms, motion prior "
              "%.1f ms, features %.1f ms (one thread); %zu labelled rows\n",
              s.scans, static_cast<double>(s.points) / n, MsSince(t0) / 1000.0, s.projection_ms / n,
              s.motion_ms / n, s.features_ms / n, s.rows());
  const std::vector<PointXYZI> timing_scan = scans->front().points_sensor;
  scans->clear();
  for (const int c : o.classes) MAPSERVER_RETURN_IF_ERROR(TrainOne(o, kind, s, c, timing_scan, image_config));
  return Status::Ok();
}

}  // namespace
}  // namespace mapserver::training

int main(int argc, char** argv) {
  mapserver::training::TrainToolOptions o;
  CLI::App app{"Train the feature-based dynamics classifiers (thesis ch. 4.3) on labelled real scans"};
  app.add_option("--data", o.data_dir, "kitti-tracking folder")->check(CLI::ExistingDirectory)->capture_default_str();
  app.add_option("--semantic-kitti", o.semantic_kitti_dir, "SemanticKITTI sequence folder (instead of --data)")
      ->check(CLI::ExistingDirectory);
  app.add_option("--first-scan", o.first_scan, "first training scan (index in the sequence)")->capture_default_str();
  app.add_option("--num-scans", o.num_scans, "training scans (default split: 0..69; 70..99 are for evaluation)")
      ->capture_default_str();
  app.add_option("--classes", o.classes, "2 (static/dynamic), 3 (static/movable/moving + motion prior) or both")
      ->capture_default_str();
  app.add_option("--kind", o.kind, "forest, boosting or svm")->capture_default_str();
  auto* trees = app.add_option("--trees", o.train.num_trees, "forest trees / boosting weak learners (boosting: 100 unless given)")
                   ->capture_default_str();
  auto* depth = app.add_option("--depth", o.train.max_depth, "maximum tree depth (boosting: 2 unless given)")
                    ->capture_default_str();
  app.add_option("--min-samples", o.train.min_samples_per_leaf, "rows below which a node is not split")
      ->capture_default_str();
  app.add_option("--samples-per-class", o.train.samples_per_class, "class-balanced sample size")->capture_default_str();
  app.add_option("--seed", o.train.seed, "sampling and training seed")->capture_default_str();
  app.add_option("--out", o.out_dir, "output folder")->capture_default_str();
  app.add_option("--labels-dir", o.labels_dir,
                 "train on the labels derive_map_labels wrote there instead of the ground truth (self-supervised)");
  app.add_option("--loader-threads", o.loader_threads, "threads reading the scans")->capture_default_str();
  app.add_option("--beams", o.beams,
                 "beams of the sensor the classifiers are for: 64 (the real scans), 32 or 16 (DERIVED by keeping "
                 "every 2nd / 4th ring; written as <kind>_<N>class_<beams>rows.yml.gz)")
      ->capture_default_str();
  CLI11_PARSE(app, argc, argv);
  // Boosting wants many shallow learners: with the forest's deep trees its vote sums saturate
  // (nearly every point gets probability ~0 or ~1) and the PR curve collapses to one point.
  if (o.kind == "boosting") {
    if (trees->count() == 0) o.train.num_trees = 100;
    if (depth->count() == 0) o.train.max_depth = 2;
  }
  const mapserver::Status status = mapserver::training::Run(o);
  if (!status.ok()) {
    std::fprintf(stderr, "train_dynamics_forest: %s\n", status.ToString().c_str());
    return 1;
  }
  return 0;
}
