// Trains the road / non-road cell classifier (thesis ch. 3.3.3) on labelled real SemanticKITTI
// frames, evaluates it on held-out frames and, with --cross-validate, leave-one-frame-out over
// all given frames. Writes the model trained on --train-frames to --out.
#include <CLI/CLI.hpp>

#include <algorithm>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <map>
#include <optional>
#include <set>
#include <string>
#include <vector>

#include "server/core/localization/road_classifier.h"
#include "server/core/localization/road_training.h"
#include "training/road/road_dataset.h"

namespace mapserver::localization {
namespace {

struct Options {
  std::string data_dir = std::string(MAPSERVER_DEFAULT_DATA_DIR) + "/kitti00-semantic-mini";
  std::vector<int> train_frames = {0, 1};
  std::vector<int> test_frames = {2};
  bool cross_validate = false;
  std::string out;
  RoadGridOptions grid;
  RoadBoostOptions boost;
  // Fewer than 64: every frame as a sensor of that many beams would have seen it, DERIVED from
  // the HDL-64 scan (WithFewerBeams).
  int beams = 64;
  // A trained model evaluated on the same held-out frames, in its own grid (e.g. the committed
  // 64-beam model on 16-beam frames).
  std::string compare_model;
};

double SecondsSince(std::chrono::steady_clock::time_point t0) {
  return std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
}

struct Pool {
  std::vector<float> features;
  std::vector<uint8_t> is_road;
  std::vector<float> range_m;
};

void Append(const LabelledRoadCells& cells, Pool* pool) {
  pool->features.insert(pool->features.end(), cells.features.begin(), cells.features.end());
  pool->is_road.insert(pool->is_road.end(), cells.is_road.begin(), cells.is_road.end());
  pool->range_m.insert(pool->range_m.end(), cells.range_m.begin(), cells.range_m.end());
}

// Accuracy by distance of the cell from the robot (far cells hold fewer, sparser points).
void PrintByRange(const RoadClassifier& model, const Pool& pool) {
  const std::vector<float> p = model.PredictRoadProbability(pool.features);
  const float bands[] = {0.f, 10.f, 20.f, 30.f, 1e9f};
  std::printf("  by range:");
  for (int b = 0; b < 4; ++b) {
    std::vector<float> pb;
    std::vector<RoadLabel> tb;
    for (size_t i = 0; i < p.size(); ++i) {
      if (pool.range_m[i] >= bands[b] && pool.range_m[i] < bands[b + 1]) {
        pb.push_back(p[i]);
        tb.push_back(pool.is_road[i] ? RoadLabel::kRoad : RoadLabel::kNonRoad);
      }
    }
    const RoadMetrics m = EvaluateRoad(pb, tb);
    if (b < 3) {
      std::printf(" %.0f-%.0f m: %zu cells acc %.3f;", static_cast<double>(bands[b]), static_cast<double>(bands[b + 1]),
                  m.cells, m.accuracy);
    } else {
      std::printf(" >= %.0f m: %zu cells acc %.3f\n", static_cast<double>(bands[b]), m.cells, m.accuracy);
    }
  }
}

std::vector<RoadLabel> AsLabels(const std::vector<uint8_t>& is_road) {
  std::vector<RoadLabel> out;
  for (const uint8_t v : is_road) out.push_back(v ? RoadLabel::kRoad : RoadLabel::kNonRoad);
  return out;
}

RoadMetrics Evaluate(const RoadClassifier& model, const Pool& pool) {
  return EvaluateRoad(model.PredictRoadProbability(pool.features), AsLabels(pool.is_road));
}

std::string FramesText(const std::vector<int>& frames) {
  std::string s;
  for (const int f : frames) s += (s.empty() ? "" : ",") + std::to_string(f);
  return s;
}

Status Run(const Options& o) {
  MAPSERVER_RETURN_IF_ERROR(o.grid.Validate());
  MAPSERVER_RETURN_IF_ERROR(o.boost.Validate());
  if (o.train_frames.empty()) return InvalidArgumentError("--train-frames: at least one frame");
  std::set<int> all(o.train_frames.begin(), o.train_frames.end());
  for (const int f : o.test_frames) {
    if (all.count(f) != 0) return InvalidArgumentError("--test-frames: frame " + std::to_string(f) + " is also a training frame");
  }
  all.insert(o.test_frames.begin(), o.test_frames.end());
  std::error_code ec;
  if (!std::filesystem::is_directory(o.data_dir + "/velodyne", ec) || !std::filesystem::is_directory(o.data_dir + "/labels", ec)) {
    return InvalidArgumentError("--data " + o.data_dir + ": expected a SemanticKITTI sequence folder with velodyne/ and labels/");
  }
  std::optional<RoadClassifier> compare;
  if (!o.compare_model.empty()) {
    StatusOr<RoadClassifier> loaded = RoadClassifier::Load(o.compare_model);
    if (!loaded.ok()) return InvalidArgumentError("--compare-model: " + loaded.status().ToString());
    compare = std::move(*loaded);
  }
  std::printf("train_road_classifier: data %s%s, train frames %s, test frames %s, cell %.2f m, range %.1f..%.1f m, "
              "min points %d, Real AdaBoost %d weak trees of depth %d\n",
              o.data_dir.c_str(),
              o.beams == 64 ? "" : (" as " + std::to_string(o.beams) + "-beam scans DERIVED by keeping 1 ring in " +
                                    std::to_string(64 / o.beams)).c_str(),
              FramesText(o.train_frames).c_str(), FramesText(o.test_frames).c_str(),
              o.grid.cell_size_m, o.grid.min_range_m, o.grid.max_range_m, o.grid.min_points_per_cell,
              o.boost.weak_count, o.boost.max_depth);
  std::map<int, Pool> pools, compare_pools;
  std::vector<PointXYZI> timing_scan;  // the last frame read, to time Classify on
  for (const int f : all) {
    StatusOr<RoadFrame> frame = LoadSemanticKittiRoadFrame(o.data_dir, f);
    if (!frame.ok()) return frame.status();
    if (o.beams != 64) {
      frame = WithFewerBeams(*frame, o.beams);
      if (!frame.ok()) return InvalidArgumentError("--" + frame.status().message());
    }
    if (compare) {
      StatusOr<LabelledRoadCells> in_its_grid = LabelledCellsOfFrame(*frame, compare->grid_options());
      if (!in_its_grid.ok()) return in_its_grid.status();
      Append(*in_its_grid, &compare_pools[f]);
    }
    timing_scan = frame->points_sensor;
    StatusOr<LabelledRoadCells> cells = LabelledCellsOfFrame(*frame, o.grid);
    if (!cells.ok()) return cells.status();
    size_t road = 0;
    for (const uint8_t v : cells->is_road) road += v;
    std::printf("frame %d: %zu points, %zu cells with >= %d points (%zu skipped with fewer), %zu labelled: %zu road, "
                "%zu non-road\n",
                f, frame->points_sensor.size(), cells->grid.cells.size(), o.grid.min_points_per_cell,
                cells->grid.skipped_cells, cells->is_road.size(), road, cells->is_road.size() - road);
    Append(*cells, &pools[f]);
  }

  const auto train_on = [&](const std::vector<int>& frames) -> StatusOr<RoadClassifier> {
    Pool train;
    for (const int f : frames) {
      train.features.insert(train.features.end(), pools[f].features.begin(), pools[f].features.end());
      train.is_road.insert(train.is_road.end(), pools[f].is_road.begin(), pools[f].is_road.end());
    }
    return RoadClassifier::Train(train.features, train.is_road, o.grid, o.boost);
  };

  const auto t0 = std::chrono::steady_clock::now();
  StatusOr<RoadClassifier> model = train_on(o.train_frames);
  if (!model.ok()) return model.status();
  std::printf("trained in %.1f s\n", SecondsSince(t0));
  for (const int f : o.train_frames) {
    std::printf("training frame %d: %s\n", f, Evaluate(*model, pools[f]).ToString().c_str());
  }
  double best_ms = 1e30;
  size_t classified_cells = 0;
  for (int rep = 0; rep < 3; ++rep) {
    const auto t1 = std::chrono::steady_clock::now();
    StatusOr<ClassifiedGrid> g = model->Classify(timing_scan, KittiTBaseVelodyne());
    if (!g.ok()) return g.status();
    best_ms = std::min(best_ms, 1000.0 * SecondsSince(t1));
    classified_cells = g->cells.size();
  }
  std::printf("Classify one scan (%zu points -> %zu cells, best of 3, one thread): %.1f ms\n", timing_scan.size(),
              classified_cells, best_ms);
  std::vector<RoadMetrics> held_out;
  for (const int f : o.test_frames) {
    held_out.push_back(Evaluate(*model, pools[f]));
    std::printf("held-out frame %d: %s\n", f, held_out.back().ToString().c_str());
    PrintByRange(*model, pools[f]);
    if (compare) {
      std::printf("held-out frame %d, --compare-model %s (its grid: min points %d): %s\n", f, o.compare_model.c_str(),
                  compare->grid_options().min_points_per_cell, Evaluate(*compare, compare_pools[f]).ToString().c_str());
      PrintByRange(*compare, compare_pools[f]);
    }
  }

  if (o.cross_validate) {
    std::vector<int> frames(all.begin(), all.end());
    std::vector<RoadMetrics> folds;
    for (const int test : frames) {
      std::vector<int> train;
      for (const int f : frames) {
        if (f != test) train.push_back(f);
      }
      StatusOr<RoadClassifier> m = train_on(train);
      if (!m.ok()) return m.status();
      folds.push_back(Evaluate(*m, pools[test]));
      std::printf("cross-validation: train %s, test frame %d: %s\n", FramesText(train).c_str(), test,
                  folds.back().ToString().c_str());
    }
    std::printf("cross-validation pooled over %zu folds: %s\n", folds.size(), CombineRoadMetrics(folds).ToString().c_str());
  }

  if (!o.out.empty()) {
    const std::filesystem::path parent = std::filesystem::path(o.out).parent_path();
    if (!parent.empty()) std::filesystem::create_directories(parent);
    MAPSERVER_RETURN_IF_ERROR(model->Save(o.out));
    std::printf("wrote %s (%ju bytes)\n", o.out.c_str(), static_cast<uintmax_t>(std::filesystem::file_size(o.out)));
  }
  return Status::Ok();
}

}  // namespace
}  // namespace mapserver::localization

int main(int argc, char** argv) {
  mapserver::localization::Options o;
  CLI::App app{"Train the road / non-road cell classifier (thesis ch. 3.3.3) on labelled SemanticKITTI frames"};
  app.add_option("--data", o.data_dir, "SemanticKITTI sequence folder (velodyne/, labels/)")
      ->check(CLI::ExistingDirectory)
      ->capture_default_str();
  app.add_option("--train-frames", o.train_frames, "frames to train on")->delimiter(',')->capture_default_str();
  app.add_option("--test-frames", o.test_frames, "held-out frames to evaluate on")->delimiter(',')->capture_default_str();
  app.add_flag("--cross-validate", o.cross_validate, "also leave-one-frame-out over all train and test frames");
  app.add_option("--out", o.out, "model file to write (.yml.gz); nothing is written without it");
  app.add_option("--weak-count", o.boost.weak_count, "boosting rounds")->capture_default_str();
  app.add_option("--depth", o.boost.max_depth, "depth of each weak tree")->capture_default_str();
  app.add_option("--min-samples", o.boost.min_samples_per_leaf, "rows below which a node is not split")
      ->capture_default_str();
  app.add_option("--cell", o.grid.cell_size_m, "grid cell size [m]")->capture_default_str();
  app.add_option("--max-range", o.grid.max_range_m, "grid radius around the robot [m]")->capture_default_str();
  app.add_option("--min-range", o.grid.min_range_m, "points closer than this are dropped [m]")->capture_default_str();
  app.add_option("--min-points", o.grid.min_points_per_cell, "cells with fewer points are skipped")
      ->capture_default_str();
  app.add_option("--beams", o.beams,
                 "beams of the sensor: 64 (the real scans), 32 or 16 (DERIVED by keeping every 2nd / 4th ring)")
      ->capture_default_str();
  app.add_option("--compare-model", o.compare_model, "a trained model also evaluated on the held-out frames");
  CLI11_PARSE(app, argc, argv);
  const mapserver::Status status = mapserver::localization::Run(o);
  if (!status.ok()) {
    std::fprintf(stderr, "train_road_classifier: %s\n", status.ToString().c_str());
    return 1;
  }
  return 0;
}
