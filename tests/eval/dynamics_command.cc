#include "tests/eval/dynamics_command.h"

#include <chrono>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <memory>
#include <nlohmann/json.hpp>

#include "readers/labelled_scans.h"
#include "server/core/dynamics/estimators.h"
#include "server/core/dynamics/point_classifier.h"
#include "tests/eval/dynamics_eval.h"
#include "tests/eval/eval_scans.h"
#include "training/map_evidence/map_evidence_fit.h"

namespace mapserver::eval {
namespace {

using nlohmann::json;
using readers::LabelledScan;

struct EvalSet {
  std::string name;
  std::string description;
  bool two_class = false;
  std::vector<LabelledScan> scans;
  size_t first_scored = 0;  // scans before it only feed the motion history
  size_t first_estimated = 0;  // where the pass without the map starts (earlier scans: map history only)
  // The map-aware pass (issue 19): every scan from 0 is estimated, fused with the map of the
  // scans before it and integrated; scans `prior` (estimated with their own motion history) are
  // integrated first, as the map another robot built.
  bool map_history = false;
  std::vector<size_t> prior;
  std::string prior_description;
  int beams = 64;
};

// The sets at each beam count of `beams` (64: as loaded; fewer: derived by KeepEveryNthRing).
StatusOr<std::vector<EvalSet>> AtBeamCounts(std::vector<EvalSet> loaded, const std::vector<int>& beams) {
  std::vector<EvalSet> out;
  const dynamics::RangeImageConfig hdl64;
  for (const int b : beams) {
    const StatusOr<int> rows_per_beam = dynamics::Hdl64RowsPerBeam(b);
    if (!rows_per_beam.ok()) return rows_per_beam.status();
    const int keep_every = *rows_per_beam;
    for (const EvalSet& set : loaded) {
      EvalSet d = set;
      d.beams = b;
      if (keep_every > 1) {
        for (LabelledScan& s : d.scans) s = KeepEveryNthRing(s, keep_every, hdl64);
        d.name += " (" + std::to_string(b) + " beams, derived)";
        d.description += "; DERIVED " + std::to_string(b) + "-beam scans: every " + std::to_string(keep_every) +
                         "th ring of the real HDL-64 scans kept (ring = the point's row in the 64-row range image "
                         "over +2..-24.8 deg), same field of view";
      }
      out.push_back(std::move(d));
    }
  }
  return out;
}

struct Method {
  std::string name;
  std::unique_ptr<dynamics::DynamicsEstimator> estimator;
};

// One --set NAME=DIR:FORMAT: loaded as its format says, described by what was read.
StatusOr<EvalSet> LoadExplicitSet(const DynamicsCommandOptions& o, const std::string& spec) {
  const size_t eq = spec.find('='), colon = spec.rfind(':');
  if (eq == std::string::npos || eq == 0 || colon == std::string::npos || colon < eq + 2) {
    return InvalidArgumentError("--set: expected NAME=DIR:FORMAT, got \"" + spec + "\"");
  }
  EvalSet s;
  s.name = spec.substr(0, eq);
  const std::string dir = spec.substr(eq + 1, colon - eq - 1), format = spec.substr(colon + 1);
  std::error_code ec;
  if (!std::filesystem::is_directory(dir, ec)) return NotFoundError("--set " + s.name + ": " + dir + " is not a folder");
  StatusOr<std::vector<LabelledScan>> scans = InvalidArgumentError(
      "unknown format \"" + format + "\" (kitti-tracking, semantic-kitti, kitti-object, squeezeseg)");
  std::string labels;
  if (format == "kitti-tracking") {
    readers::KittiLoadOptions k;
    k.num_scans = 1000000;
    k.remove_ground = false;
    scans = readers::LoadKittiTracking(dir, k);
    s.first_scored = static_cast<size_t>(o.warmup_scans);
    s.map_history = o.map_evidence_model != "none";
    labels = "3 classes from the track boxes (moving/parked by world-frame track speed), camera view only; the first " +
             std::to_string(o.warmup_scans) + " scans are motion history, not scored";
  } else if (format == "semantic-kitti") {
    scans = readers::LoadSemanticKitti(dir);
    s.map_history = o.map_evidence_model != "none";
    labels = "3 classes from the point labels";
  } else if (format == "kitti-object") {
    scans = readers::LoadKittiObject(dir, 0.4);
    s.two_class = true;
    labels = "2 classes: boxes grown 0.4 m = dynamic; single frames";
  } else if (format == "squeezeseg") {
    scans = readers::LoadSqueezeSeg(dir);
    s.two_class = true;
    labels = "2 classes: car/pedestrian/cyclist = dynamic; single frames";
  }
  if (!scans.ok()) return Status(scans.status().code(), "--set " + s.name + ": " + scans.status().message());
  if (scans->size() <= s.first_scored) {
    return InvalidArgumentError("--set " + s.name + ": " + dir + " has " + std::to_string(scans->size()) +
                                " scans, none after the motion history");
  }
  s.description = format + " folder " + dir + ", " + std::to_string(scans->size()) + " scans (frames " +
                  std::to_string(scans->front().frame) + ".." + std::to_string(scans->back().frame) + "); " + labels;
  s.scans = std::move(*scans);
  return s;
}

StatusOr<std::vector<EvalSet>> LoadSets(const DynamicsCommandOptions& o) {
  std::vector<EvalSet> sets;
  if (!o.sets.empty()) {
    for (const std::string& spec : o.sets) {
      auto s = LoadExplicitSet(o, spec);
      if (!s.ok()) return s.status();
      sets.push_back(std::move(*s));
    }
    return sets;
  }
  {
    readers::KittiLoadOptions k;
    const bool with_map = o.map_evidence_model != "none";
    const int warmup_start = std::max(0, o.tracking_first_test_scan - o.warmup_scans);
    // With the map: every scan before the test scans builds the map first.
    k.first_scan = with_map ? 0 : warmup_start;
    k.num_scans = (o.quick ? 10 : 100) + (o.tracking_first_test_scan - k.first_scan);
    k.remove_ground = false;
    auto scans = readers::LoadKittiTracking(o.data_dir + "/kitti-tracking-0000", k);
    if (!scans.ok()) return scans.status();
    EvalSet s;
    s.name = "kitti-tracking-0000 test scans";
    s.description = "real KITTI tracking seq. 0000, scans " + std::to_string(o.tracking_first_test_scan) + ".." +
                    std::to_string(k.first_scan + static_cast<int>(scans->size()) - 1) +
                    " (temporal split: the models trained on scans 0..69); 3 classes from the track boxes, "
                    "moving/parked by world-frame track speed; camera view only";
    s.first_scored = static_cast<size_t>(o.tracking_first_test_scan - k.first_scan);
    s.first_estimated = static_cast<size_t>(warmup_start - k.first_scan);
    s.map_history = with_map;
    s.scans = std::move(*scans);
    sets.push_back(std::move(s));
  }
  if (o.quick) return sets;
  if (auto scans = readers::LoadSemanticKitti(o.data_dir + "/kitti00-semantic-mini"); scans.ok()) {
    EvalSet s;
    s.name = "kitti00-semantic-mini";
    s.description = "real SemanticKITTI seq. 00 frames 0..5 (another drive; 3 classes from the point labels; "
                    "frame 0 has no motion history)";
    s.scans = std::move(*scans);
    s.map_history = o.map_evidence_model != "none";
    // Frames 3..5 (the same street 0.3-0.5 s later, unlabelled) stand in for a map another robot
    // built before: there are no frames before frame 0 in this set.
    for (size_t i = 3; i < s.scans.size(); ++i) s.prior.push_back(i);
    s.prior_description = "frames 3..5 integrated first, as the map another robot built of this street";
    sets.push_back(std::move(s));
  } else {
    return scans.status();
  }
  if (auto scans = readers::LoadKittiObject(o.data_dir + "/kitti-object-2frames", 0.4); scans.ok()) {
    EvalSet s;
    s.name = "kitti-object-2frames";
    s.description = "real KITTI object frames 000000, 000002 (2 classes: boxes grown 0.4 m = dynamic; single "
                    "frames, no motion history)";
    s.two_class = true;
    s.scans = std::move(*scans);
    sets.push_back(std::move(s));
  } else {
    return scans.status();
  }
  if (auto scans = readers::LoadSqueezeSeg(o.data_dir + "/squeezeseg-kitti-raw"); scans.ok()) {
    EvalSet s;
    s.name = "squeezeseg-kitti-raw";
    s.description = "real KITTI raw 2011_09_26_0001 SqueezeSeg samples (2 classes: car/pedestrian/cyclist = "
                    "dynamic; front 90 deg only; single frames, no motion history)";
    s.two_class = true;
    s.scans = std::move(*scans);
    sets.push_back(std::move(s));
  } else {
    return scans.status();
  }
  return sets;
}

// The range image a sensor of `beams` rings is configured with (DynamicsConfig::image): the
// HDL-64's field of view and columns, one row per beam, or the HDL-64's own 64 rows when the
// options ask for it.
dynamics::RangeImageConfig SensorImage(const DynamicsCommandOptions& o, int beams) {
  dynamics::RangeImageConfig image;
  if (o.beams_image == "sensor") image.height = beams;
  return image;
}

StatusOr<std::vector<Method>> MakeMethods(const DynamicsCommandOptions& o, const dynamics::RangeImageConfig& image) {
  std::vector<Method> methods;
  std::vector<std::string> names = o.methods;
  const bool explicit_list = !names.empty();
  if (!explicit_list) names = dynamics::DynamicsEstimatorNames();
  for (const std::string& name : names) {
    dynamics::DynamicsConfig c;
    c.estimator = name;
    c.model_dir = o.model_dir;
    c.image = image;
    auto e = dynamics::MakeDynamicsEstimator(c);
    if (!e.ok()) {
      if (explicit_list) return e.status();
      std::fprintf(stderr, "mapeval dynamics: skipping %s: %s\n", name.c_str(), e.status().ToString().c_str());
      continue;
    }
    methods.push_back({name, std::move(*e)});
  }
  if (!o.compare_dir.empty()) {
    for (const char* kind : {"boosting", "svm"}) {
      const std::string path = o.compare_dir + "/" + kind + "_2class.yml.gz";
      if (!std::filesystem::exists(path)) continue;
      auto model = dynamics::PointClassifier::Load(path);
      if (!model.ok()) return model.status();
      dynamics::DynamicsConfig c;
      c.image = image;
      auto e = dynamics::MakeClassifierEstimator(std::move(*model), c, kind);
      if (!e.ok()) return e.status();
      methods.push_back({kind, std::move(*e)});
    }
  }
  if (methods.empty()) return InvalidArgumentError("methods: none could be built");
  return methods;
}

json CurveJson(const std::vector<DynamicsScore::PrPoint>& curve) {
  json pts = json::array();
  // Every 50th threshold (21 points) keeps the JSON readable; the PNG has the full curve.
  for (size_t i = 0; i < curve.size(); i += DynamicsScore::kBins / 20) {
    pts.push_back({{"threshold", curve[i].threshold}, {"precision", curve[i].precision}, {"recall", curve[i].recall}});
  }
  return pts;
}

json ScoreJson(const DynamicsScore& score, double ms_per_scan, const dynamics::DynamicsStageTimes& mean_times) {
  const std::vector<double> iou = score.Iou();
  json j;
  double mean = 0;
  const char* names3[] = {"static", "movable", "moving"};
  const char* names2[] = {"static", "dynamic"};
  for (size_t c = 0; c < iou.size(); ++c) {
    j["iou"][score.two_class() ? names2[c] : names3[c]] = iou[c];
    mean += iou[c];
  }
  j["iou"]["mean"] = mean / static_cast<double>(iou.size());
  const size_t k = score.two_class() ? 2 : 3;
  json conf = json::array();
  for (size_t t = 0; t < k; ++t) {
    json row = json::array();
    for (size_t e = 0; e < k; ++e) row.push_back(score.confusion()[t][e]);
    conf.push_back(row);
  }
  j["confusion_truth_by_predicted"] = conf;
  const std::optional<DynamicsScore::PrPoint> eer = score.EqualErrorPoint();
  json eer_json = nullptr;  // degenerate curve (e.g. all-static): no crossing
  if (eer) {
    eer_json = {{"threshold", eer->threshold}, {"precision", eer->precision}, {"recall", eer->recall},
                {"value", eer->precision}};
  }
  j["dynamic_vs_static"] = {{"equal_error_rate_point", eer_json},
                            {"average_precision", score.AveragePrecision()},
                            {"pr_curve", CurveJson(score.PrCurve())}};
  j["points"] = score.points();
  j["ms_per_scan"] = ms_per_scan;
  j["ms_per_scan_by_stage"] = {{"range_image", mean_times.range_image_ms},
                               {"motion_prior", mean_times.motion_prior_ms},
                               {"features", mean_times.features_ms},
                               {"inference", mean_times.inference_ms},
                               {"back_projection", mean_times.back_projection_ms}};
  return j;
}


struct MapRun {
  json report;
  std::vector<DynamicsScore::PrPoint> curve;
};

// The map-aware pass of one method over one set (see EvalSet::map_history), scored on the scans
// from set.first_scored; with_prior integrates set.prior first.
StatusOr<MapRun> RunWithMap(const EvalSet& set, dynamics::DynamicsEstimator& estimator,
                            const mapping::MapEvidenceModel& model, bool with_prior) {
  mapping::MapConfig mc;
  mc.ray_tracing = mapping::RayTracing::kEndCell;  // the server's default
  auto map = mapping::MultiClassMap::Create(mc);
  if (!map.ok()) return map.status();
  if (with_prior) {
    std::vector<LabelledScan> prior;
    for (size_t i : set.prior) prior.push_back(set.scans[i]);
    estimator.Reset();
    MAPSERVER_RETURN_IF_ERROR(training::RunMapAware(estimator, prior, **map, &model, [](const training::MapAwareScan&) {}));
  }
  estimator.Reset();
  DynamicsScore score(set.two_class);
  double estimate_ms = 0, evidence_ms = 0;
  size_t timed = 0, known = 0, scored_points = 0;
  std::vector<LabelledScan> scans(set.scans.begin(), set.scans.end());
  if (with_prior) {
    // The prior's scans are not this drive's history: only the labelled ones before them run.
    scans.resize(std::min(scans.size(), set.prior.front()));
  }
  MAPSERVER_RETURN_IF_ERROR(training::RunMapAware(estimator, scans, **map, &model, [&](const training::MapAwareScan& v) {
    if (v.index < set.first_scored) return;
    const LabelledScan& s = scans[v.index];
    score.Add(v.integrated, s.truth, s.labelled);
    estimate_ms += v.estimate_ms;
    evidence_ms += v.evidence_ms;
    ++timed;
    for (size_t p = 0; p < s.labelled.size(); ++p) {
      if (!s.labelled[p]) continue;
      ++scored_points;
      known += v.evidence[p][mapping::kKnown] != 0.f;
    }
  }));
  const double n = static_cast<double>(std::max<size_t>(timed, 1));
  MapRun run;
  run.report = ScoreJson(score, (estimate_ms + evidence_ms) / n, estimator.last_stage_times());
  run.report.erase("ms_per_scan_by_stage");
  run.report["ms_per_scan_estimator"] = estimate_ms / n;
  run.report["ms_per_scan_map_evidence"] = evidence_ms / n;
  run.report["scored_points_in_known_cells"] = known;
  run.report["scored_points_in_known_cells_share"] =
      scored_points > 0 ? static_cast<double>(known) / static_cast<double>(scored_points) : 0.0;
  run.curve = score.PrCurve();
  return run;
}

std::string FileSafe(std::string s) {
  for (char& ch : s) {
    if (!std::isalnum(static_cast<unsigned char>(ch)) && ch != '-') ch = '_';
  }
  return s;
}

}  // namespace

int RunDynamicsCommand(const DynamicsCommandOptions& o, bool as_json) {
  const auto fail = [](const Status& s) {
    std::cerr << "mapeval dynamics: " << s.ToString() << "\n";
    return 1;
  };
  std::error_code png_dir_error;
  std::filesystem::create_directories(o.png_dir, png_dir_error);
  if (png_dir_error) return fail(InvalidArgumentError("png-dir: cannot create " + o.png_dir + ": " + png_dir_error.message()));
  auto loaded = LoadSets(o);
  if (!loaded.ok()) return fail(loaded.status());
  auto sets = AtBeamCounts(std::move(*loaded), o.beams);
  if (!sets.ok()) return fail(sets.status());
  if (o.beams_image != "sensor" && o.beams_image != "hdl64") {
    return fail(InvalidArgumentError("beams-image: expected sensor or hdl64, got \"" + o.beams_image + "\""));
  }
  int methods_beams = 64;
  auto methods = MakeMethods(o, SensorImage(o, methods_beams));
  if (!methods.ok()) return fail(methods.status());
  std::optional<mapping::MapEvidenceModel> map_model;
  std::string map_model_path;
  if (o.map_evidence_model != "none") {
    dynamics::DynamicsConfig dc;
    dc.model_dir = o.model_dir;
    map_model_path = o.map_evidence_model.empty() ? dc.ResolvedModelDir() + "/map_evidence.json" : o.map_evidence_model;
    auto m = mapping::LoadMapEvidenceModel(map_model_path);
    if (!m.ok()) return fail(m.status());
    map_model = *m;
  }

  json out = {{"command", "dynamics"},
              {"note", "real labelled data, small: the learned models trained on 70 scans of ONE KITTI tracking "
                       "sequence (kitti-tracking-0000 scans 0..69); every number below is on scans not trained on"},
              {"datasets", json::array()}};
  if (map_model) out["map_evidence_model"] = map_model_path;
  for (EvalSet& set : *sets) {
    if (set.beams != methods_beams) {
      methods_beams = set.beams;
      methods = MakeMethods(o, SensorImage(o, methods_beams));
      if (!methods.ok()) return fail(methods.status());
    }
    const dynamics::RangeImageConfig sensor_image = SensorImage(o, set.beams);
    json dj = {{"name", set.name},
               {"description", set.description},
               {"classes", set.two_class ? 2 : 3},
               {"beams", set.beams},
               {"range_image", {{"height", sensor_image.height}, {"width", sensor_image.width},
                                {"fov_up_deg", sensor_image.fov_up_deg}, {"fov_down_deg", sensor_image.fov_down_deg},
                                {"cnn", sensor_image.height < 64 ? "each row shown as " +
                                                                     std::to_string(64 / sensor_image.height) +
                                                                     " rows of the 64-row model"
                                                                 : "the model's 64 rows"}}}};
    std::array<size_t, kNumDynamicTypes> counts{};
    for (size_t i = set.first_scored; i < set.scans.size(); ++i) {
      const LabelledScan& s = set.scans[i];
      for (size_t p = 0; p < s.truth.size(); ++p) {
        if (s.labelled[p]) ++counts[static_cast<size_t>(s.truth[p])];
      }
    }
    dj["scored_scans"] = set.scans.size() - set.first_scored;
    if (set.two_class) {
      dj["labelled_points"] = {{"static", counts[0]}, {"dynamic", counts[1] + counts[2]}};
    } else {
      dj["labelled_points"] = {{"static", counts[0]}, {"movable", counts[1]}, {"moving", counts[2]}};
    }
    std::vector<PrCurveSeries> series;
    for (Method& m : *methods) {
      m.estimator->Reset();
      DynamicsScore score(set.two_class);
      double total_ms = 0;
      dynamics::DynamicsStageTimes sum;
      size_t timed = 0;
      for (size_t i = set.first_estimated; i < set.scans.size(); ++i) {
        const LabelledScan& s = set.scans[i];
        dynamics::DynamicsFrame f{s.points_sensor, s.T_map_sensor, s.has_pose, s.timestamp_s};
        const auto t0 = std::chrono::steady_clock::now();
        auto p = m.estimator->Estimate(f);
        const double ms = std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - t0).count();
        if (!p.ok()) return fail(p.status());
        if (i < set.first_scored) continue;
        score.Add(*p, s.truth, s.labelled);
        total_ms += ms;
        const dynamics::DynamicsStageTimes& t = m.estimator->last_stage_times();
        sum.range_image_ms += t.range_image_ms;
        sum.motion_prior_ms += t.motion_prior_ms;
        sum.features_ms += t.features_ms;
        sum.inference_ms += t.inference_ms;
        sum.back_projection_ms += t.back_projection_ms;
        ++timed;
      }
      const double n = static_cast<double>(std::max<size_t>(timed, 1));
      sum.range_image_ms /= n;
      sum.motion_prior_ms /= n;
      sum.features_ms /= n;
      sum.inference_ms /= n;
      sum.back_projection_ms /= n;
      dj["methods"][m.name] = ScoreJson(score, total_ms / n, sum);
      series.push_back({m.name, score.PrCurve()});
      if (!map_model || !set.map_history) continue;
      for (const bool with_prior : {false, true}) {
        if (with_prior && set.prior.empty()) continue;
        auto run = RunWithMap(set, *m.estimator, *map_model, with_prior);
        if (!run.ok()) return fail(run.status());
        const std::string name = m.name + (with_prior ? "+map+prior" : "+map");
        dj["methods"][name] = run->report;
        series.push_back({name, run->curve});
      }
    }
    if (map_model && set.map_history) {
      dj["map_evidence"] = {{"history", "map built from the scans before each test scan, each integrated with "
                                        "the fused probabilities it was estimated with (the server's default map: "
                                        "0.2 m, end_cell tracing)"}};
      if (!set.prior.empty()) dj["map_evidence"]["prior"] = set.prior_description;
    }
    const std::string png = o.png_dir + "/dynamics_pr_" + FileSafe(set.name) + ".png";
    if (Status st = WritePrCurvePng(png, "dynamic vs static: " + set.name, series); !st.ok()) return fail(st);
    dj["pr_curve_png"] = png;
    out["datasets"].push_back(dj);
  }

  if (as_json) {
    std::cout << out.dump(2) << "\n";
    return 0;
  }
  for (const json& d : out["datasets"]) {
    std::printf("%s (%s)\n", d["name"].get<std::string>().c_str(), d["description"].get<std::string>().c_str());
    for (const auto& [name, m] : d["methods"].items()) {
      std::printf("  %-14s IoU", name.c_str());
      for (const auto& [cls, v] : m["iou"].items()) std::printf(" %s %.3f", cls.c_str(), v.get<double>());
      const json& eer = m["dynamic_vs_static"]["equal_error_rate_point"];
      std::printf("  EER %.3f  AP %.3f  %.1f ms/scan\n", eer.is_null() ? 0.0 : eer["value"].get<double>(),
                  m["dynamic_vs_static"]["average_precision"].get<double>(), m["ms_per_scan"].get<double>());
    }
    std::printf("  PR curves: %s\n", d["pr_curve_png"].get<std::string>().c_str());
  }
  return 0;
}

}  // namespace mapserver::eval
