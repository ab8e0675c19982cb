#include "tests/eval/localize_command.h"

#include <nlohmann/json.hpp>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <string>
#include <memory>
#include <numbers>
#include <random>

#include "server/core/localization/geo_projection.h"
#include "server/core/mapping/multi_class_map.h"
#include "server/pipeline/map_static_view.h"
#include "server/pipeline/robot_pipeline.h"
#include "tests/eval/odometry_eval.h"
#include "tests/eval/pose_sets.h"

namespace mapserver::eval {
namespace {

using nlohmann::json;

// Where the SYNTHETIC GNSS fixes are projected from: the map frame's x, y taken as east, north
// at a place in Karlsruhe (where the KITTI sets were recorded).
constexpr localization::GeoPoint kFixOrigin{49.011, 8.4237, 110.0};

struct Summary {
  double mean = 0.0, p95 = 0.0, max = 0.0;
  size_t n = 0;
};
Summary Summarize(std::vector<double> v) {
  Summary s;
  s.n = v.size();
  if (v.empty()) return s;
  std::sort(v.begin(), v.end());
  double sum = 0.0;
  for (double x : v) sum += x;
  s.mean = sum / static_cast<double>(v.size());
  s.p95 = v[static_cast<size_t>(std::ceil(0.95 * static_cast<double>(v.size() - 1)))];
  s.max = v.back();
  return s;
}
json SummaryJson(const Summary& s) { return {{"mean", s.mean}, {"p95", s.p95}, {"max", s.max}, {"frames", s.n}}; }


const char* SourceName(pipeline::PoseSource s) {
  switch (s) {
    case pipeline::PoseSource::kProvided:
      return "provided";
    case pipeline::PoseSource::kLocalized:
      return "localized";
    case pipeline::PoseSource::kOdometry:
      return "odometry";
    case pipeline::PoseSource::kRegistered:
      return "registered";
  }
  return "?";
}

struct Frames {
  std::vector<Scan> scans;
  std::vector<Transform3d> T_map_sensor;  // truth (the first scan's frame)
  std::vector<Transform3d> T_odom_sensor;  // truth chained with SYNTHETIC drift
  std::vector<double> timestamps_s;
};

// Frame i as the robot sends it, compensated for the sweep's motion (by the odometry since
// frame i - 1) as the pipeline does with SweepCompensation.
pipeline::IngestFrame FrameAt(const Frames& f, size_t i, const pipeline::SweepCompensation& sweep) {
  pipeline::IngestFrame frame;
  frame.seq = i + 1;
  frame.timestamp_s = f.timestamps_s[i];
  frame.points_sensor = f.scans[i].points_sensor;
  frame.rings = f.scans[i].ring;
  frame.T_odom_base = f.T_odom_sensor[i];  // base = sensor
  if (i > 0) pipeline::CompensateSweep(sweep, pipeline::PreviousOdometry{f.T_odom_sensor[i - 1], f.timestamps_s[i - 1]}, &frame);
  return frame;
}

pipeline::SweepCompensation SweepOf(const LocalizeCommandOptions& o) {
  pipeline::SweepCompensation sweep;
  sweep.enabled = o.deskew;
  return sweep;
}

registration::MapLocalizerOptions RegistrationOptions(const LocalizeCommandOptions& o) {
  registration::MapLocalizerOptions r;
  if (!o.stages_m.empty()) r.stages_m = o.stages_m;
  if (o.registration_voxel_m > 0.0) r.registration_voxel_m = o.registration_voxel_m;
  if (o.max_iterations > 0) r.icp.max_iterations = o.max_iterations;
  return r;
}

pipeline::MapLocalization MapLocalizationOf(const mapping::MultiClassMap& map, const LocalizeCommandOptions& o) {
  pipeline::MapLocalization m;
  m.options = RegistrationOptions(o);
  m.map = std::make_shared<pipeline::MapStaticView>(map);
  StatusOr<localization::GeoProjection> projection = localization::GeoProjection::Create(kFixOrigin);
  if (projection.ok()) m.projection = *projection;
  return m;
}

double Ms(std::chrono::steady_clock::time_point since) {
  return std::chrono::duration<double, std::milli>(std::chrono::steady_clock::now() - since).count();
}

// The first pass: the map from every map_every-th frame with its true pose.
StatusOr<std::unique_ptr<mapping::MultiClassMap>> BuildMap(const Frames& f, const LocalizeCommandOptions& o,
                                                          json* report) {
  const pipeline::SweepCompensation sweep = SweepOf(o);
  mapping::MapConfig config;
  StatusOr<std::unique_ptr<mapping::MultiClassMap>> map = mapping::MultiClassMap::Create(config);
  if (!map.ok()) return map.status();
  dynamics::DynamicsConfig dynamics;
  dynamics.estimator = o.estimator;
  StatusOr<std::unique_ptr<pipeline::RobotPipeline>> robot = pipeline::RobotPipeline::Create("mapper", dynamics);
  if (!robot.ok()) return robot.status();
  const auto start = std::chrono::steady_clock::now();
  size_t mapped = 0;
  for (size_t i = 0; i < f.scans.size(); i += static_cast<size_t>(o.map_every)) {
    pipeline::IngestFrame frame = FrameAt(f, i, sweep);
    frame.T_map_sensor = f.T_map_sensor[i];
    StatusOr<pipeline::FrameResult> result = (*robot)->Process(frame, **map);
    if (!result.ok()) return result.status();
    ++mapped;
  }
  const mapping::MapStats stats = (*map)->Stats();
  const pipeline::MapStaticView view(**map);
  const std::optional<Eigen::AlignedBox3d> bounds = view.Bounds();
  const size_t static_points = bounds ? view.StaticPoints(*bounds).size() : 0;
  *report = {{"frames", mapped},
             {"estimator", o.estimator},
             {"known_cells", stats.known_cells},
             {"static_cells", static_points},
             {"build_s", Ms(start) / 1000.0}};
  return map;
}

// Tracking: the first frame's pose known, the others withheld.
json EvaluateTracking(const Frames& f, const mapping::MultiClassMap& map, const LocalizeCommandOptions& o) {
  const pipeline::SweepCompensation sweep = SweepOf(o);
  pipeline::PoseTracker tracker({}, MapLocalizationOf(map, o));
  std::unique_ptr<pipeline::RobotPipeline> robot;
  if (!o.tracking_estimator.empty()) {
    dynamics::DynamicsConfig dynamics;
    dynamics.estimator = o.tracking_estimator;
    pipeline::MapLocalization in_map = MapLocalizationOf(map, o);
    in_map.estimate_before_registration = !o.register_before_estimate;
    StatusOr<std::unique_ptr<pipeline::RobotPipeline>> made =
        pipeline::RobotPipeline::Create("tracked", dynamics, {}, nullptr, std::move(in_map));
    if (!made.ok()) return {{"error", made.status().ToString()}};
    robot = std::move(*made);
  }
  const auto resolve = [&](const pipeline::IngestFrame& frame) -> StatusOr<pipeline::FramePose> {
    if (robot == nullptr) return tracker.Resolve(frame);
    StatusOr<pipeline::PreparedFrame> prepared = robot->Prepare(frame);
    if (!prepared.ok()) return prepared.status();
    return prepared->result.pose;
  };
  std::vector<double> t_in, t_out, yaw_in, yaw_out, t_odom, yaw_odom, ms;
  std::map<std::string, size_t> sources;
  size_t failures = 0;
  json per_frame = json::array();
  for (size_t i = 0; i < f.scans.size(); ++i) {
    pipeline::IngestFrame frame = FrameAt(f, i, sweep);
    if (i == 0) frame.T_map_sensor = f.T_map_sensor[0];
    const auto start = std::chrono::steady_clock::now();
    StatusOr<pipeline::FramePose> pose = resolve(frame);
    const double elapsed = Ms(start);
    if (!pose.ok()) {
      ++failures;
      continue;
    }
    if (i == 0) continue;
    ms.push_back(elapsed);
    ++sources[SourceName(pose->source)];
    const double t_err = (pose->T_map_sensor.translation() - f.T_map_sensor[i].translation()).norm();
    const double yaw_err = YawDifferenceDeg(pose->T_map_sensor, f.T_map_sensor[i]);
    const bool in_map = i % static_cast<size_t>(o.map_every) == 0;
    (in_map ? t_in : t_out).push_back(t_err);
    (in_map ? yaw_in : yaw_out).push_back(yaw_err);
    // The odometry alone from the first frame's pose.
    const Transform3d odometry = f.T_map_sensor[0] * f.T_odom_sensor[0].inverse() * f.T_odom_sensor[i];
    t_odom.push_back((odometry.translation() - f.T_map_sensor[i].translation()).norm());
    yaw_odom.push_back(YawDifferenceDeg(odometry, f.T_map_sensor[i]));
    const Eigen::Vector3d e_sensor = f.T_map_sensor[i].inverse() * pose->T_map_sensor.translation();
    per_frame.push_back({{"frame", i}, {"source", SourceName(pose->source)}, {"translation_error_m", t_err},
                         {"error_in_sensor_frame_m", {e_sensor.x(), e_sensor.y(), e_sensor.z()}},
                         {"yaw_error_deg", yaw_err}, {"ms", elapsed}});
  }
  std::vector<double> t_all = t_in, yaw_all = yaw_in;
  t_all.insert(t_all.end(), t_out.begin(), t_out.end());
  yaw_all.insert(yaw_all.end(), yaw_out.begin(), yaw_out.end());
  return {{"frames", f.scans.size() - 1},
          {"pipeline", robot == nullptr ? json("pose tracker alone")
                                        : json({{"estimator", o.tracking_estimator},
                                                {"order", o.register_before_estimate ? "register, then estimate"
                                                                                     : "estimate, then register"}})},
          {"sources", sources},
          {"errors", failures},
          {"translation_error_m", SummaryJson(Summarize(t_all))},
          {"yaw_error_deg", SummaryJson(Summarize(yaw_all))},
          {"frames_in_map", {{"translation_error_m", SummaryJson(Summarize(t_in))},
                             {"yaw_error_deg", SummaryJson(Summarize(yaw_in))}}},
          {"frames_not_in_map", {{"translation_error_m", SummaryJson(Summarize(t_out))},
                                 {"yaw_error_deg", SummaryJson(Summarize(yaw_out))}}},
          {"odometry_alone", {{"translation_error_m", SummaryJson(Summarize(t_odom))},
                              {"yaw_error_deg", SummaryJson(Summarize(yaw_odom))}}},
          {"ms_per_frame", SummaryJson(Summarize(ms))},
          {"per_frame", per_frame}};
}

// Starts with a GNSS fix `gnss_offset_m` off (with_gnss) or with no prior, from start frames
// spread over the set.
// kGnss: a SYNTHETIC fix gnss_offset_m off; kNone: no prior; kElsewhere: no prior, and the
// scans are of another set (another place): every convergence is a false one.
enum class StartPrior { kGnss, kNone, kElsewhere };

json EvaluateStarts(const Frames& f, const mapping::MultiClassMap& map, const LocalizeCommandOptions& o,
                    StartPrior prior) {
  const bool with_gnss = prior == StartPrior::kGnss;
  const pipeline::SweepCompensation sweep = SweepOf(o);
  const pipeline::MapLocalization localization = MapLocalizationOf(map, o);
  std::mt19937 rng(20);
  std::uniform_real_distribution<double> direction(0.0, 2.0 * std::numbers::pi);
  const size_t usable = f.scans.size() > static_cast<size_t>(o.max_start_frames)
                            ? f.scans.size() - static_cast<size_t>(o.max_start_frames)
                            : 1;
  const int starts = std::max(1, std::min<int>(o.starts, static_cast<int>(usable)));
  json runs = json::array();
  size_t converged = 0, false_convergences = 0;
  std::vector<double> frames_to_converge, seconds_to_converge, search_ms, relocalization_ms, error_m, error_deg;
  for (int s = 0; s < starts; ++s) {
    const size_t first = static_cast<size_t>(s) * usable / static_cast<size_t>(starts);
    pipeline::PoseTracker tracker({}, localization);
    json run = {{"start_frame", first}, {"converged", false}};
    double compute_ms = 0.0;
    for (size_t i = first; i < f.scans.size() && i < first + static_cast<size_t>(o.max_start_frames); ++i) {
      pipeline::IngestFrame frame = FrameAt(f, i, sweep);
      if (with_gnss && localization.projection) {
        const double a = direction(rng);
        const Eigen::Vector3d fix_map =
            f.T_map_sensor[i].translation() + o.gnss_offset_m * Eigen::Vector3d(std::cos(a), std::sin(a), 0.0);
        const localization::GeoPoint fix = localization.projection->ToGeodetic(fix_map);
        frame.gnss = pipeline::GnssFix{fix.lat_deg, fix.lon_deg, fix.alt_m, o.gnss_offset_m};
      }
      const auto start = std::chrono::steady_clock::now();
      StatusOr<pipeline::FramePose> pose = tracker.Resolve(frame);
      const double elapsed = Ms(start);
      compute_ms += elapsed;
      if (i == first) search_ms.push_back(elapsed);
      if (!pose.ok() || pose->source != pipeline::PoseSource::kRegistered || !pose->converged) continue;
      const double t_err = (pose->T_map_sensor.translation() - f.T_map_sensor[i].translation()).norm();
      const double yaw_err = YawDifferenceDeg(pose->T_map_sensor, f.T_map_sensor[i]);
      const bool wrong = prior == StartPrior::kElsewhere || t_err > o.false_m || yaw_err > o.false_deg;
      ++converged;
      false_convergences += wrong ? 1 : 0;
      frames_to_converge.push_back(static_cast<double>(i - first + 1));
      seconds_to_converge.push_back(f.timestamps_s[i] - f.timestamps_s[first]);
      relocalization_ms.push_back(compute_ms);
      error_m.push_back(t_err);
      error_deg.push_back(yaw_err);
      run = {{"start_frame", first}, {"converged", true}, {"false", wrong}, {"frames", i - first + 1},
             {"compute_ms", compute_ms}, {"translation_error_m", t_err}, {"yaw_error_deg", yaw_err}};
      break;
    }
    runs.push_back(run);
  }
  const std::string prior_name = prior == StartPrior::kGnss
                                     ? "gnss_fix_" + std::to_string(static_cast<int>(o.gnss_offset_m)) + "m_off_SYNTHETIC"
                                     : (prior == StartPrior::kNone ? "none" : "none_scans_of_elsewhere");
  return {{"prior", prior_name},
          {"runs", starts},
          {"converged", converged},
          {"false_convergences", false_convergences},
          {"frames_to_converge", SummaryJson(Summarize(frames_to_converge))},
          {"seconds_of_data_to_converge", SummaryJson(Summarize(seconds_to_converge))},
          {"first_frame_ms", SummaryJson(Summarize(search_ms))},
          {"compute_ms_to_converge", SummaryJson(Summarize(relocalization_ms))},
          {"translation_error_at_convergence_m", SummaryJson(Summarize(error_m))},
          {"yaw_error_at_convergence_deg", SummaryJson(Summarize(error_deg))},
          {"per_run", runs}};
}

// A set's frames, the map of its first pass and its report so far.
struct EvaluatedSet {
  std::string name;
  Frames frames;
  std::unique_ptr<mapping::MultiClassMap> map;
  json report;
};

StatusOr<EvaluatedSet> EvaluateSet(const PoseSet& set, const LocalizeCommandOptions& o) {
  EvaluatedSet out;
  out.name = set.name;
  Frames& f = out.frames;
  const size_t n = o.max_frames > 0 ? std::min(o.max_frames, set.T_first_sensor.size()) : set.T_first_sensor.size();
  for (size_t i = 0; i < n; ++i) {
    StatusOr<Scan> scan = set.read(i);
    if (!scan.ok()) return scan.status();
    f.scans.push_back(std::move(*scan));
    f.T_map_sensor.push_back(set.T_first_sensor[i]);
    f.timestamps_s.push_back(set.timestamps_s[i]);
  }
  f.T_odom_sensor = ChainWithDrift(f.T_map_sensor, {o.drift_scale_error, o.drift_yaw_deg_per_100m});
  json map_report;
  StatusOr<std::unique_ptr<mapping::MultiClassMap>> map = BuildMap(f, o, &map_report);
  if (!map.ok()) return map.status();
  out.map = std::move(*map);
  double length_m = 0.0;
  for (size_t i = 1; i < n; ++i) length_m += (f.T_map_sensor[i].translation() - f.T_map_sensor[i - 1].translation()).norm();
  out.report = {{"name", set.name}, {"dir", set.dir}, {"truth", set.truth}, {"frames", n}, {"length_m", length_m},
                {"map", map_report}};
  out.report["tracking"] = EvaluateTracking(f, *out.map, o);
  out.report["starts"] = json::array(
      {EvaluateStarts(f, *out.map, o, StartPrior::kGnss), EvaluateStarts(f, *out.map, o, StartPrior::kNone)});
  return out;
}

}  // namespace

int RunLocalizeCommand(const LocalizeCommandOptions& o, bool as_json) {
  const std::vector<std::string> specs = o.sets.empty() ? DefaultPoseSetSpecs(o.data_dir) : o.sets;
  json report = {{"options",
                  {{"estimator", o.estimator},
                   {"map_every", o.map_every},
                   {"sweep_compensation", o.deskew},
                   {"registration",
                    {{"stages_m", RegistrationOptions(o).stages_m},
                     {"voxel_m", RegistrationOptions(o).registration_voxel_m},
                     {"max_iterations", RegistrationOptions(o).icp.max_iterations}}},
                   {"synthetic_drift", {{"scale_error", o.drift_scale_error}, {"yaw_deg_per_100m", o.drift_yaw_deg_per_100m}}},
                   {"synthetic_gnss_offset_m", o.gnss_offset_m},
                   {"false_convergence", {{"translation_m", o.false_m}, {"yaw_deg", o.false_deg}}}}},
                 {"sets", json::array()}};
  std::vector<EvaluatedSet> evaluated;
  for (const std::string& spec : specs) {
    StatusOr<PoseSet> set = LoadPoseSetSpec(spec);
    if (!set.ok()) {
      std::fprintf(stderr, "mapeval localize: %s\n", set.status().ToString().c_str());
      return set.status().code() == StatusCode::kInvalidArgument ? 2 : 1;
    }
    StatusOr<EvaluatedSet> result = EvaluateSet(*set, o);
    if (!result.ok()) {
      std::fprintf(stderr, "mapeval localize: %s: %s\n", set->name.c_str(), result.status().ToString().c_str());
      return 1;
    }
    evaluated.push_back(std::move(*result));
  }
  // Scans of each other set searched for in each set's map: a robot that is not in the map.
  for (EvaluatedSet& in : evaluated) {
    json elsewhere = json::array();
    for (const EvaluatedSet& from : evaluated) {
      if (&from == &in) continue;
      json starts = EvaluateStarts(from.frames, *in.map, o, StartPrior::kElsewhere);
      starts["scans_of"] = from.name;
      elsewhere.push_back(std::move(starts));
    }
    in.report["starts_elsewhere"] = std::move(elsewhere);
    report["sets"].push_back(std::move(in.report));
  }
  if (as_json) {
    std::printf("%s\n", report.dump(2).c_str());
    return 0;
  }
  for (const json& s : report["sets"]) {
    std::printf("%s (%zu frames, %.1f m; truth: %s); map from %zu frames, %zu static cells\n",
                s["name"].get<std::string>().c_str(), s["frames"].get<size_t>(), s["length_m"].get<double>(),
                s["truth"].get<std::string>().c_str(), s["map"]["frames"].get<size_t>(),
                s["map"]["static_cells"].get<size_t>());
    const json& t = s["tracking"];
    std::printf("  tracking: translation %.3f m mean, %.3f p95; yaw %.3f deg mean, %.3f p95; %.1f ms per frame "
                "(odometry alone %.3f m mean)\n",
                t["translation_error_m"]["mean"].get<double>(), t["translation_error_m"]["p95"].get<double>(),
                t["yaw_error_deg"]["mean"].get<double>(), t["yaw_error_deg"]["p95"].get<double>(),
                t["ms_per_frame"]["mean"].get<double>(), t["odometry_alone"]["translation_error_m"]["mean"].get<double>());
    json all_starts = s["starts"];
    for (const json& st : s["starts_elsewhere"]) all_starts.push_back(st);
    for (const json& st : all_starts) {
      std::printf("  start, prior %s: %zu/%d converged, %zu false, %.1f frames to converge (mean), first frame %.0f ms\n",
                  st["prior"].get<std::string>().c_str(), st["converged"].get<size_t>(), st["runs"].get<int>(),
                  st["false_convergences"].get<size_t>(), st["frames_to_converge"]["mean"].get<double>(),
                  st["first_frame_ms"]["mean"].get<double>());
    }
  }
  return 0;
}

}  // namespace mapserver::eval
