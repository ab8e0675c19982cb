// derive_map_labels: per-point training labels of an unlabelled drive from the map it builds
// (issue 19, self-supervision; the rules are in map_labels.h). Writes one NNNNNN.label per scan
// and map_labels.json (the rules, the counts and, when the drive has ground truth, the labels'
// precision and recall against it: the truth is read for that report only, never for a label).
// train_dynamics_forest --labels-dir and export_cnn_dataset --labels-dir train on the files.
#include <CLI/CLI.hpp>
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>
#include <string>

#include "readers/labelled_scans.h"
#include "training/map_labels/map_labels.h"

namespace mapserver::training {
namespace {

struct Options {
  std::string data_dir = std::string(MAPSERVER_DEFAULT_DATA_DIR) + "/kitti-tracking-0000";
  int first_scan = 0;
  int num_scans = 70;  // scans 70..99 of kitti-tracking-0000 are mapeval's test scans
  double voxel_size_m = 0.2;
  std::string ray_tracing = "end_cell";
  MapLabelOptions rules;
  std::string out_dir;
};

int Fail(const Status& s) {
  std::fprintf(stderr, "derive_map_labels: %s\n", s.ToString().c_str());
  return 1;
}

nlohmann::ordered_json QualityJson(const MapLabelQuality& q) {
  nlohmann::ordered_json j;
  j["points"] = q.points;
  j["ignored"] = q.ignored;
  for (size_t c = 0; c < kNumDynamicTypes; ++c) {
    const auto t = static_cast<DynamicType>(c);
    j[std::string(DynamicTypeName(t))] = {{"labelled", q.labelled[c]},
                             {"labelled_with_truth", q.labelled_with_truth[c]},
                             {"truth", q.truth[c]},
                             {"precision", q.Precision(t)},
                             {"recall", q.Recall(t)}};
  }
  return j;
}

int Run(const Options& o) {
  const auto t0 = std::chrono::steady_clock::now();
  if (o.out_dir.empty()) return Fail(InvalidArgumentError("out: an output folder is needed"));
  readers::KittiLoadOptions k;
  k.first_scan = o.first_scan;
  k.num_scans = o.num_scans;
  k.remove_ground = false;  // as the training tools load the scans
  auto scans = readers::LoadKittiTracking(o.data_dir, k);
  if (!scans.ok()) return Fail(scans.status());
  mapping::MapConfig mc;
  mc.voxel_size_m = o.voxel_size_m;
  auto tracing = mapping::ParseRayTracing(o.ray_tracing);
  if (!tracing.ok()) return Fail(tracing.status());
  mc.ray_tracing = *tracing;
  auto labels = DeriveMapLabels(*scans, mc, o.rules);
  if (!labels.ok()) return Fail(labels.status());
  const Status written = WriteMapLabels(o.out_dir, *scans, *labels);
  if (!written.ok()) return Fail(written);
  const MapLabelQuality q = CompareWithTruth(*scans, *labels);
  const double wall_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();

  nlohmann::ordered_json j;
  j["format"] = "mapserver-map-labels-1";
  j["data"] = o.data_dir;
  j["scans"] = {{"first", o.first_scan}, {"count", scans->size()}};
  j["map"] = {{"voxel_size_m", o.voxel_size_m}, {"ray_tracing", o.ray_tracing}, {"integrated_with", "every point static"}};
  j["rules"] = {{"free_radius_cells", o.rules.free_radius_cells},
                {"freed_min_misses", o.rules.freed_min_misses},
                {"static_min_scans", o.rules.static_min_scans},
                {"static_max_miss_ratio", o.rules.static_max_miss_ratio},
                {"moving_max_run", o.rules.moving_max_run},
                {"ground_z_m", o.rules.ground_z_m},
                {"label_movable", o.rules.label_movable},
                {"movable_min_run", o.rules.movable_min_run}};
  j["label_file"] = "NNNNNN.label: one byte per point (0 none, 1 static, 2 movable, 3 moving), kitti tracking order, ground kept";
  j["quality_against_the_real_labels"] = QualityJson(q);
  j["wall_s"] = wall_s;
  std::ofstream f(std::filesystem::path(o.out_dir) / "map_labels.json");
  f << j.dump(2) << "\n";
  if (!f) return Fail(InternalError("out: cannot write map_labels.json"));
  std::printf("%s\n", j.dump(2).c_str());
  return 0;
}

}  // namespace
}  // namespace mapserver::training

int main(int argc, char** argv) {
  mapserver::training::Options o;
  CLI::App app{"Per-point training labels of a drive from the map it builds (no annotation)"};
  app.add_option("--data-dir", o.data_dir, "KITTI tracking drive (its labels, if any, only grade the result)")
      ->check(CLI::ExistingDirectory)
      ->capture_default_str();
  app.add_option("--first-scan", o.first_scan, "First scan")->capture_default_str();
  app.add_option("--num-scans", o.num_scans, "Scans (default 70: kitti-tracking-0000 70..99 are mapeval's test)")
      ->capture_default_str();
  app.add_option("--voxel-size", o.voxel_size_m, "Map voxel size [m]")->capture_default_str();
  app.add_option("--ray-tracing", o.ray_tracing, "every_ray | end_cell")->capture_default_str();
  app.add_option("--free-radius", o.rules.free_radius_cells, "Freed: neighbours within this many cells free too")
      ->capture_default_str();
  app.add_option("--freed-min-misses", o.rules.freed_min_misses, "Freed: at least this many misses in the cell")
      ->capture_default_str();
  app.add_option("--static-min-scans", o.rules.static_min_scans, "Static: cell hit in at least this many scans")
      ->capture_default_str();
  app.add_option("--static-max-miss-ratio", o.rules.static_max_miss_ratio, "Static: misses at most this times hits")
      ->capture_default_str();
  app.add_option("--moving-max-run", o.rules.moving_max_run, "Moving: occupancy of at most this many scans")
      ->capture_default_str();
  app.add_flag("--label-movable", o.rules.label_movable, "Also label movable (occupied long, then freed)");
  app.add_option("--ground-z", o.rules.ground_z_m, "Never dynamic below this height [m, sensor frame]")
      ->capture_default_str();
  app.add_option("--movable-min-run", o.rules.movable_min_run, "Movable: occupancy of at least this many scans")
      ->capture_default_str();
  app.add_option("--out", o.out_dir, "Output folder of the label files")->required();
  CLI11_PARSE(app, argc, argv);
  return mapserver::training::Run(o);
}
