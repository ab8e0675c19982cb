// train_map_evidence: fits the map-evidence fusion (server/core/mapping/map_evidence.h) and
// writes it as map_evidence.json.
//
// The scans of a labelled drive are estimated in time order by the chosen estimator and
// integrated into a multi-class map (the server's default map settings) with the estimator's own
// probabilities; for the scans of the fit range, every labelled point gives a sample (the
// estimator's probabilities, the map's evidence before the scan was integrated, the truth). The
// default fit range is kitti-tracking-0000 scans 60..69, which the default CNN and forests did
// not train on (their validation scans); scans 70..99 are the evaluation's and must not be used.
#include <CLI/CLI.hpp>
#include <algorithm>
#include <chrono>
#include <cstdio>
#include <fstream>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "readers/labelled_scans.h"
#include "server/core/dynamics/estimators.h"
#include "training/cnn/cnn_dataset.h"
#include "training/map_evidence/map_evidence_fit.h"

namespace mapserver::training {
namespace {

struct Options {
  std::string data_dir = std::string(MAPSERVER_DEFAULT_DATA_DIR) + "/kitti-tracking-0000";
  std::string estimator = dynamics::kCnnEstimator;
  std::string model_dir;  // the estimator's models; empty = the committed defaults
  int first_fit_scan = 60;
  int last_fit_scan = 69;
  double voxel_size_m = 0.2;
  std::string ray_tracing = "end_cell";
  double l2 = 1e-3;
  int free_radius_cells = mapping::kDefaultFreeRadiusCells;
  // These would act as a per-class bias in known cells (known; rich_static, whose three type
  // shares sum to 1; rich_hits, at least log 2 in every cell with hits): on the fit scans they
  // re-calibrate the estimator instead of weighing the map, which did not carry over to the
  // test scans (docs/benchmarks.md, "Map-aware motion evidence").
  std::vector<std::string> fixed_zero{"known", "rich_static", "rich_hits"};
  // 32 or 16: the scans DERIVED from the HDL-64 by keeping every 2nd / 4th ring, estimated with
  // a range image of one row per beam (as mapeval dynamics --beams scores them).
  int beams = 64;
  std::string out;  // default: models/dynamics/map_evidence.json, map_evidence_<beams>rows.json below 64
};

int Fail(const Status& s) {
  std::fprintf(stderr, "train_map_evidence: %s\n", s.ToString().c_str());
  return 1;
}

int Run(const Options& o) {
  const auto t_start = std::chrono::steady_clock::now();
  if (o.first_fit_scan < 1 || o.last_fit_scan < o.first_fit_scan) {
    return Fail(InvalidArgumentError("first-fit-scan: need 1 <= first-fit-scan <= last-fit-scan (scans before it build the map)"));
  }
  if (o.last_fit_scan >= 70) {
    std::fprintf(stderr, "train_map_evidence: warning: fit scans reach %d; scans 70..99 are mapeval's test scans\n",
                 o.last_fit_scan);
  }
  readers::KittiLoadOptions k;
  k.first_scan = 0;
  k.num_scans = o.last_fit_scan + 1;
  k.remove_ground = false;
  auto scans = readers::LoadKittiTracking(o.data_dir, k);
  if (!scans.ok()) return Fail(scans.status());
  const StatusOr<int> rows_per_beam = dynamics::Hdl64RowsPerBeam(o.beams);
  if (!rows_per_beam.ok()) return Fail(rows_per_beam.status());
  if (*rows_per_beam > 1) {
    const dynamics::RangeImageConfig hdl64;
    for (readers::LabelledScan& s : *scans) s = KeepEveryNthRing(s, *rows_per_beam, hdl64);
  }
  if (static_cast<int>(scans->size()) <= o.first_fit_scan) {
    return Fail(InvalidArgumentError("first-fit-scan: the drive has only " + std::to_string(scans->size()) + " scans"));
  }
  dynamics::DynamicsConfig dc;
  dc.estimator = o.estimator;
  dc.model_dir = o.model_dir;
  dc.image.height = o.beams;
  auto estimator = dynamics::MakeDynamicsEstimator(dc);
  if (!estimator.ok()) return Fail(estimator.status());
  mapping::MapConfig mc;
  mc.voxel_size_m = o.voxel_size_m;
  auto tracing = mapping::ParseRayTracing(o.ray_tracing);
  if (!tracing.ok()) return Fail(tracing.status());
  mc.ray_tracing = *tracing;
  auto map = mapping::MultiClassMap::Create(mc);
  if (!map.ok()) return Fail(map.status());

  std::vector<MapEvidenceSample> samples;
  std::array<size_t, kNumDynamicTypes> per_class{};
  size_t known = 0;
  Status st = RunMapAware(**estimator, *scans, **map, nullptr, [&](const MapAwareScan& v) {
    if (static_cast<int>(v.index) < o.first_fit_scan) return;
    const readers::LabelledScan& s = (*scans)[v.index];
    for (size_t p = 0; p < s.truth.size(); ++p) {
      if (!s.labelled[p]) continue;
      samples.push_back({v.estimate[p], v.evidence[p], s.truth[p]});
      ++per_class[static_cast<size_t>(s.truth[p])];
      known += v.evidence[p][mapping::kKnown] != 0.f;
    }
  }, o.free_radius_cells);
  if (!st.ok()) return Fail(st);

  // Reciprocal class frequency, the rarest at most 50 times the commonest, scaled to mean 1 (as
  // the CNN's loss weights).
  MapEvidenceFitOptions fo;
  fo.l2 = o.l2;
  for (const std::string& name : o.fixed_zero) {
    const auto& names = mapping::MapEvidenceFeatureNames();
    const auto it = std::find(names.begin(), names.end(), name);
    if (it == names.end()) return Fail(InvalidArgumentError("fixed-zero: unknown feature \"" + name + "\""));
    fo.fixed_zero[static_cast<size_t>(it - names.begin())] = true;
  }
  double sum = 0;
  const double n = static_cast<double>(samples.size());
  for (size_t c = 0; c < kNumDynamicTypes; ++c) {
    fo.class_weights[c] = per_class[c] > 0 ? n / static_cast<double>(per_class[c]) : 0.0;
  }
  const double lowest = std::min({fo.class_weights[0] > 0 ? fo.class_weights[0] : 1e300,
                                  fo.class_weights[1] > 0 ? fo.class_weights[1] : 1e300,
                                  fo.class_weights[2] > 0 ? fo.class_weights[2] : 1e300});
  for (double& w : fo.class_weights) w = std::min(w, 50.0 * lowest);
  for (double w : fo.class_weights) sum += w;
  for (double& w : fo.class_weights) w *= 3.0 / sum;
  MapEvidenceFitReport report;
  auto model = FitMapEvidenceModel(samples, fo, &report);
  if (!model.ok()) return Fail(model.status());
  model->free_radius_cells = o.free_radius_cells;

  const double wall_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t_start).count();
  nlohmann::ordered_json t;
  t["data"] = o.data_dir;
  t["map_built_from_scans"] = {0, o.last_fit_scan};
  t["fit_scans"] = {o.first_fit_scan, o.last_fit_scan};
  t["estimator"] = o.estimator;
  t["map"] = {{"voxel_size_m", o.voxel_size_m}, {"ray_tracing", o.ray_tracing},
              {"integrated_with", "the estimator's probabilities (no fusion while fitting)"}};
  t["samples"] = {{"static", per_class[0]}, {"movable", per_class[1]}, {"moving", per_class[2]},
                  {"in_known_cells", known}};
  t["class_weights"] = fo.class_weights;
  t["l2"] = o.l2;
  t["fixed_zero"] = o.fixed_zero;
  t["newton_iterations"] = report.iterations;
  t["weighted_nll"] = {{"estimator_alone", report.loss_before}, {"fused", report.loss_after}};
  t["wall_s"] = wall_s;
  std::ofstream out(o.out, std::ios::binary);
  if (!out) return Fail(InvalidArgumentError("out: cannot write " + o.out));
  out << mapping::MapEvidenceModelJson(*model, t.dump());
  if (!out.flush()) return Fail(InvalidArgumentError("out: cannot write " + o.out));
  std::printf("train_map_evidence: %zu samples (%zu in known cells), weighted NLL %.4f -> %.4f in %d Newton steps, "
              "%.1f s; wrote %s\n",
              samples.size(), known, report.loss_before, report.loss_after, report.iterations, wall_s, o.out.c_str());
  return 0;
}

}  // namespace
}  // namespace mapserver::training

int main(int argc, char** argv) {
  mapserver::training::Options o;
  CLI::App app{"Fit the map-evidence fusion on a labelled KITTI tracking drive"};
  app.add_option("--data-dir", o.data_dir, "KITTI tracking drive (default: the shared kitti-tracking-0000)")
      ->check(CLI::ExistingDirectory);
  app.add_option("--estimator", o.estimator, "Single-scan estimator whose output is fused (default cnn)");
  app.add_option("--model-dir", o.model_dir, "The estimator's models (default: the committed models/dynamics)")
      ->check(CLI::ExistingDirectory);
  app.add_option("--first-fit-scan", o.first_fit_scan, "First scan whose points are samples (scans before build the map)");
  app.add_option("--last-fit-scan", o.last_fit_scan, "Last scan whose points are samples");
  app.add_option("--voxel-size", o.voxel_size_m, "Map voxel size [m]");
  app.add_option("--ray-tracing", o.ray_tracing, "every_ray | end_cell (the server's default)");
  app.add_option("--l2", o.l2, "Ridge on the weights");
  app.add_option("--free-radius", o.free_radius_cells, "Cells around a point that must be free too (0..3)")
      ->check(CLI::Range(0, 3));
  app.add_option("--fixed-zero", o.fixed_zero, "Features whose weights stay 0 (default: known rich_static rich_hits)");
  app.add_option("--beams", o.beams, "64, or 32 / 16: fit on scans derived by keeping every 2nd / 4th ring")
      ->capture_default_str();
  app.add_option("--out", o.out, "Model file to write (default: models/dynamics/map_evidence.json, "
                                 "map_evidence_<beams>rows.json for fewer beams)");
  CLI11_PARSE(app, argc, argv);
  if (o.out.empty()) {
    o.out = std::string(MAPSERVER_MODEL_DIR) + "/dynamics/" +
            (o.beams == 64 ? std::string("map_evidence.json") : "map_evidence_" + std::to_string(o.beams) + "rows.json");
  }
  return mapserver::training::Run(o);
}
