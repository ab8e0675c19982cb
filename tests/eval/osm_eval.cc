#include "tests/eval/osm_eval.h"

#include <algorithm>
#include <cmath>
#include <numbers>
#include <cstdio>
#include <filesystem>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "readers/enu_trajectory_csv.h"
#include "readers/kitti_oxts.h"
#include "tests/bench/cpu_time.h"

namespace mapserver::eval {
namespace {

using localization::ClassifiedGrid;
using localization::OdometryDelta;
using localization::Pose2d;

using bench::ThreadCpuSeconds;

}  // namespace

StatusOr<OsmEvalDrive> LoadOxtsDrive(const std::string& dir, const localization::GeoProjection& projection,
                                     size_t max_frames) {
  StatusOr<std::vector<readers::OxtsRecord>> records = readers::ReadKittiOxtsDir(dir);
  if (!records.ok()) return records.status();
  if (records->size() < 2) return InvalidArgumentError(dir + ": fewer than two OXTS records");
  const size_t n = max_frames > 0 ? std::min(max_frames, records->size()) : records->size();
  OsmEvalDrive d;
  d.name = dir.substr(dir.find_last_of('/') + 1);
  const double t0 = (*records)[0].timestamp_s;
  for (size_t i = 0; i < n; ++i) {
    const readers::OxtsRecord& r = (*records)[i];
    const Eigen::Vector2d p = projection.ToMap2d(r.lat_deg, r.lon_deg);
    d.t_s.push_back(r.timestamp_s - t0);
    // OXTS yaw: 0 = east, counter-clockwise, i.e. the ENU yaw (meridian convergence over the
    // drive's ~1 km is below 0.001 rad).
    d.truth_map.push_back({p.x(), p.y(), r.yaw_rad});
    d.vf_mps.push_back(r.vf_mps);
    d.wz_radps.push_back(r.wz_radps);
  }
  return d;
}

namespace {

// A drive from timed poses: speed along the heading and yaw rate by central differences
// (one-sided at the ends).
OsmEvalDrive DriveFromPoses(std::string name, const std::vector<readers::EnuTrajectoryPose>& poses, size_t n) {
  OsmEvalDrive d;
  d.name = std::move(name);
  for (size_t i = 0; i < n; ++i) {
    d.t_s.push_back(poses[i].t_s - poses[0].t_s);
    d.truth_map.push_back({poses[i].x_east_m, poses[i].y_north_m, poses[i].yaw_rad});
    // Central differences (one-sided at the ends): the speed along the heading, the yaw rate.
    const size_t a = i == 0 ? 0 : i - 1, b = i + 1 < poses.size() ? i + 1 : i;
    const double dt = poses[b].t_s - poses[a].t_s;
    const double dx = poses[b].x_east_m - poses[a].x_east_m, dy = poses[b].y_north_m - poses[a].y_north_m;
    const double dyaw = std::remainder(poses[b].yaw_rad - poses[a].yaw_rad, 2.0 * M_PI);
    d.vf_mps.push_back((dx * std::cos(poses[i].yaw_rad) + dy * std::sin(poses[i].yaw_rad)) / dt);
    d.wz_radps.push_back(dyaw / dt);
  }
  return d;
}

}  // namespace

StatusOr<OsmEvalDrive> LoadEnuCsvDrive(const std::string& path, size_t max_frames) {
  StatusOr<readers::EnuTrajectory> trajectory = readers::ReadEnuTrajectoryCsv(path);
  if (!trajectory.ok()) return trajectory.status();
  const std::vector<readers::EnuTrajectoryPose>& poses = trajectory->poses;
  if (poses.size() < 2) return InvalidArgumentError(path + ": fewer than two poses");
  const size_t n = max_frames > 0 ? std::min(max_frames, poses.size()) : poses.size();
  return DriveFromPoses(std::filesystem::path(path).stem().string(), poses, n);
}

StatusOr<OsmEvalDrive> SyntheticRouteDrive(const planning::RoadGraph& graph, planning::TravelMode mode,
                                           double length_m, double speed_mps, uint64_t seed) {
  if (!(length_m > 0.0) || !(speed_mps > 0.0)) return InvalidArgumentError("length_m / speed_mps: must be > 0");
  const uint8_t layer = mode == planning::TravelMode::kFoot ? planning::kFootLayer : planning::kVehicleLayer;
  std::vector<uint32_t> nodes;  // nodes on an edge of the layer
  for (const planning::RoadEdge& e : graph.edges) {
    if ((e.layers & layer) == 0) continue;
    nodes.push_back(e.from);
    nodes.push_back(e.to);
  }
  std::sort(nodes.begin(), nodes.end());
  nodes.erase(std::unique(nodes.begin(), nodes.end()), nodes.end());
  if (nodes.size() < 2) return NotFoundError(std::string("the ") + planning::TravelModeName(mode) + " layer has no roads");
  StatusOr<planning::RoutePlanner> planner =
      planning::RoutePlanner::Create(std::make_shared<const planning::RoadGraph>(graph));
  if (!planner.ok()) return planner.status();
  std::mt19937_64 rng(seed * 2654435761ull + 97);
  std::uniform_int_distribution<size_t> pick(0, nodes.size() - 1);
  planning::Route best;
  for (int attempt = 0; attempt < 200 && best.road_length_m < length_m; ++attempt) {
    const Eigen::Vector2d a = graph.nodes_map[nodes[pick(rng)]], b = graph.nodes_map[nodes[pick(rng)]];
    // Far enough apart that the route can be as long as asked, not so far that it crosses the city.
    const double gap = (a - b).norm();
    if (gap < 0.5 * length_m || gap > 1.5 * length_m) continue;
    planning::RouteOptions ro;
    ro.mode = mode;
    StatusOr<planning::Route> r = planner->Plan(a, b, ro);
    if (r.ok() && r->road_length_m > best.road_length_m) best = std::move(*r);
  }
  if (best.polyline_map.size() < 2) {
    return NotFoundError(std::string("no ") + planning::TravelModeName(mode) + " route of " + std::to_string(length_m) +
                         " m between the network's nodes");
  }
  // Sample the polyline at speed · 0.1 s, at most length_m.
  std::vector<readers::EnuTrajectoryPose> poses;
  const double step = 0.1 * speed_mps;
  double along = 0.0;  // of the next sample from the start of the current segment
  for (size_t s = 0; s + 1 < best.polyline_map.size(); ++s) {
    const Eigen::Vector2d p = best.polyline_map[s], q = best.polyline_map[s + 1];
    const double len = (q - p).norm();
    for (; along < len; along += step) {
      const Eigen::Vector2d x = p + (q - p) * (along / len);
      poses.push_back({0.1 * static_cast<double>(poses.size()), x.x(), x.y(), 0.0});
      if (static_cast<double>(poses.size()) * step >= length_m) break;
    }
    if (static_cast<double>(poses.size()) * step >= length_m) break;
    along -= len;
  }
  if (poses.size() < 3) return NotFoundError("the synthetic route is shorter than three samples");
  // Yaw along the path, smoothed over ±1 s so that corners are turns, not jumps.
  const size_t half = 10;
  for (size_t i = 0; i < poses.size(); ++i) {
    const size_t a = i >= half ? i - half : 0, b = std::min(poses.size() - 1, i + half);
    poses[i].yaw_rad = std::atan2(poses[b].y_north_m - poses[a].y_north_m, poses[b].x_east_m - poses[a].x_east_m);
  }
  return DriveFromPoses(std::string("SYNTHETIC ") + planning::TravelModeName(mode) + " route, seed " +
                            std::to_string(seed) + ", " + std::to_string(static_cast<int>(length_m)) + " m at " +
                            std::to_string(speed_mps) + " m/s",
                        poses, poses.size());
}

OsmEvalDrive OffroadVariant(const OsmEvalDrive& drive, double offset_left_m) {
  OsmEvalDrive d = drive;
  d.name = drive.name + " shifted " + std::to_string(offset_left_m) + " m left (SYNTHETIC off-road)";
  for (size_t i = 0; i < d.truth_map.size(); ++i) {
    Pose2d& p = d.truth_map[i];
    p.x_m -= offset_left_m * std::sin(p.yaw_rad);
    p.y_m += offset_left_m * std::cos(p.yaw_rad);
    d.vf_mps[i] = drive.vf_mps[i] - offset_left_m * drive.wz_radps[i];
  }
  return d;
}

std::vector<OdometryDelta> SimulateOdometry(const OsmEvalDrive& drive, const OdometryNoise& noise, uint64_t seed) {
  std::mt19937_64 rng(seed * 0x9E3779B97F4A7C15ull + 17);
  std::normal_distribution<double> n(0.0, 1.0);
  std::vector<OdometryDelta> out;
  for (size_t k = 1; k < drive.t_s.size(); ++k) {
    const double dt = drive.t_s[k] - drive.t_s[k - 1];
    const double v = 0.5 * (drive.vf_mps[k] + drive.vf_mps[k - 1]);
    const double w = 0.5 * (drive.wz_radps[k] + drive.wz_radps[k - 1]);
    const double ds = v * dt * (1.0 + noise.forward_fraction * n(rng));
    const double dyaw = (w + noise.yaw_bias_radps + noise.yaw_rate_sigma_radps * n(rng)) * dt;
    // Arc of constant curvature: the chord is at half the rotation.
    out.push_back({ds * std::cos(0.5 * dyaw), ds * std::sin(0.5 * dyaw), dyaw});
  }
  return out;
}

ClassifiedGrid SimulateClassifiedScan(const localization::DistanceField& roads, const Pose2d& T_map_base,
                                      const ScanSimOptions& o, std::mt19937_64* rng) {
  ClassifiedGrid g;
  g.cell_size_m = o.cell_size_m;
  const double c = std::cos(T_map_base.yaw_rad), s = std::sin(T_map_base.yaw_rad);
  const int r = static_cast<int>(std::floor(o.radius_m / o.cell_size_m));
  std::uniform_real_distribution<double> u(0.0, 1.0);
  for (int iy = -r; iy <= r; ++iy) {
    for (int ix = -r; ix <= r; ++ix) {
      const Eigen::Vector2d b(ix * o.cell_size_m, iy * o.cell_size_m);
      if (b.norm() > o.radius_m) continue;
      const Eigen::Vector2d m(T_map_base.x_m + c * b.x() - s * b.y(), T_map_base.y_m + s * b.x() + c * b.y());
      bool road = static_cast<double>(roads.BilinearM(m)) <= o.road_half_width_m;
      if (o.error_rate > 0.0 && u(*rng) < o.error_rate) road = !road;
      g.cells.push_back({b, road ? 1.f : 0.f});
    }
  }
  return g;
}

StatusOr<OsmRunResult> RunOsmLocalization(const OsmEvalDrive& drive,
                                          std::shared_ptr<const localization::DistanceField> field,
                                          const OsmRunSpec& spec, const OsmRunOptions& options) {
  if (drive.truth_map.size() < 2) return InvalidArgumentError("drive: fewer than two frames");
  const std::vector<OdometryDelta> odometry = SimulateOdometry(drive, options.odometry, spec.seed);
  StatusOr<std::unique_ptr<localization::Localizer>> made =
      localization::MakeLocalizer(spec.method, field, options.filter);
  if (!made.ok()) return made.status();
  localization::Localizer& loc = **made;
  const bool needs_scan = spec.method == localization::LocalizerMethod::kRoadClassification;
  ScanSimOptions scan = options.scan;
  scan.error_rate = spec.error_rate;
  std::mt19937_64 scan_rng(spec.seed * 7919 + 3);

  OsmRunResult r;
  r.drive_s = drive.duration_s();
  localization::LocalizerInit init;
  init.mode = spec.mode;
  init.pose = drive.truth_map[0];
  init.seed = spec.seed * 104729 + 11;
  if (spec.mode == localization::InitMode::kGlobal && !options.global_area.empty()) {
    init.area_map = options.global_area;
  } else if (spec.mode == localization::InitMode::kGlobal && options.global_offset_m > 0.0) {
    std::mt19937_64 offset_rng(spec.seed * 15485863 + 5);
    const double a = std::uniform_real_distribution<double>(0.0, 2.0 * std::numbers::pi)(offset_rng);
    init.pose.x_m += options.global_offset_m * std::cos(a);
    init.pose.y_m += options.global_offset_m * std::sin(a);
  }
  double t0 = ThreadCpuSeconds();
  MAPSERVER_RETURN_IF_ERROR(loc.Init(init));
  r.compute_s += ThreadCpuSeconds() - t0;
  bool global_phase_over = false;
  double particles_sum = 0.0;
  auto record = [&](size_t k) -> Status {
    const double ts = ThreadCpuSeconds();
    StatusOr<localization::PoseEstimate> e = loc.Estimate();
    r.compute_s += ThreadCpuSeconds() - ts;
    if (!e.ok()) return e.status();
    r.error_m.push_back(std::hypot(e->T_map_base.x_m - drive.truth_map[k].x_m,
                                   e->T_map_base.y_m - drive.truth_map[k].y_m));
    r.final_particles = e->num_particles;
    r.max_particles = std::max(r.max_particles, e->num_particles);
    if (!global_phase_over) {
      global_phase_over = e->converged;
      r.global_phase_s = drive.t_s[k];
      r.global_phase_compute_s = r.compute_s;
      particles_sum += static_cast<double>(e->num_particles);
      r.mean_particles_global_phase = particles_sum / static_cast<double>(k + 1);
    }
    return Status::Ok();
  };
  MAPSERVER_RETURN_IF_ERROR(record(0));
  for (size_t k = 1; k < drive.truth_map.size(); ++k) {
    ClassifiedGrid grid;
    const bool update = (k % static_cast<size_t>(std::max(1, options.update_stride))) == 0;
    if (update && needs_scan) grid = SimulateClassifiedScan(*field, drive.truth_map[k], scan, &scan_rng);
    const double ts = ThreadCpuSeconds();
    MAPSERVER_RETURN_IF_ERROR(loc.Predict(odometry[k - 1]));
    if (update) {
      MAPSERVER_RETURN_IF_ERROR(loc.Update(grid));
      ++r.updates;
    }
    r.compute_s += ThreadCpuSeconds() - ts;
    MAPSERVER_RETURN_IF_ERROR(record(k));
  }
  for (size_t k = 0; k < r.error_m.size(); ++k) {
    if (r.error_m[k] < options.converge_m) {
      r.first_below_s = drive.t_s[k];
      break;
    }
  }
  // Converged from the first frame after the last one at or above the bound.
  size_t last_bad = r.error_m.size();
  for (size_t k = r.error_m.size(); k-- > 0;) {
    if (r.error_m[k] >= options.converge_m) {
      last_bad = k;
      break;
    }
  }
  if (last_bad == r.error_m.size()) {
    r.converge_s = 0.0;
  } else if (last_bad + 1 < r.error_m.size()) {
    r.converge_s = drive.t_s[last_bad + 1];
  }
  return r;
}

Status WriteErrorPlotPng(const std::string& path, const std::string& title, const std::vector<ErrorCurve>& curves) {
  constexpr int kW = 900, kH = 480, kLeft = 70, kRight = 20, kTop = 40, kBottom = 50;
  cv::Mat img(kH, kW, CV_8UC3, cv::Scalar(255, 255, 255));
  const int pw = kW - kLeft - kRight, ph = kH - kTop - kBottom;
  double t_max = 1.0;
  for (const ErrorCurve& c : curves) {
    if (!c.t_s.empty()) t_max = std::max(t_max, c.t_s.back());
  }
  constexpr double kLogMin = -1.0, kLogMax = 3.0;  // 0.1 m … 1000 m
  const auto to_px = [&](double t, double err) {
    const double l = std::clamp(std::log10(std::max(err, 1e-3)), kLogMin, kLogMax);
    return cv::Point(kLeft + static_cast<int>(std::lround(t / t_max * pw)),
                     kTop + static_cast<int>(std::lround((kLogMax - l) / (kLogMax - kLogMin) * ph)));
  };
  for (int e = static_cast<int>(kLogMin); e <= static_cast<int>(kLogMax); ++e) {
    for (int m = 1; m <= 9 && (e < kLogMax || m == 1); ++m) {
      const double v = m * std::pow(10.0, e);
      cv::line(img, to_px(0, v), to_px(t_max, v), m == 1 ? cv::Scalar(200, 200, 200) : cv::Scalar(238, 238, 238), 1);
    }
    char label[16];
    std::snprintf(label, sizeof label, "%g m", std::pow(10.0, e));
    cv::putText(img, label, to_px(0, std::pow(10.0, e)) + cv::Point(-62, 4), cv::FONT_HERSHEY_SIMPLEX, 0.4,
                cv::Scalar(0, 0, 0), 1);
  }
  const double t_step = t_max > 400 ? 100.0 : (t_max > 100 ? 50.0 : 10.0);
  for (double t = 0.0; t <= t_max + 1e-9; t += t_step) {
    char label[16];
    std::snprintf(label, sizeof label, "%.0f", t);
    cv::putText(img, label, to_px(t, 0.1) + cv::Point(-10, 18), cv::FONT_HERSHEY_SIMPLEX, 0.4, cv::Scalar(0, 0, 0), 1);
  }
  cv::rectangle(img, to_px(0, 1000.0), to_px(t_max, 0.1), cv::Scalar(0, 0, 0), 1);
  cv::line(img, to_px(0, 5.0), to_px(t_max, 5.0), cv::Scalar(120, 120, 120), 1, cv::LINE_4);  // convergence bound
  cv::putText(img, title, cv::Point(kLeft, 25), cv::FONT_HERSHEY_SIMPLEX, 0.5, cv::Scalar(0, 0, 0), 1);
  cv::putText(img, "time [s]", cv::Point(kLeft + pw / 2 - 20, kH - 12), cv::FONT_HERSHEY_SIMPLEX, 0.45,
              cv::Scalar(0, 0, 0), 1);
  const cv::Scalar colours[] = {{20, 20, 210}, {30, 140, 30}, {200, 60, 20}, {160, 40, 160},
                                {0, 140, 230}, {90, 90, 90},  {200, 190, 0}, {40, 80, 140}};
  for (size_t s = 0; s < curves.size(); ++s) {
    const cv::Scalar colour = colours[s % std::size(colours)];
    std::vector<cv::Point> pts;
    for (size_t k = 0; k < curves[s].t_s.size(); ++k) pts.push_back(to_px(curves[s].t_s[k], curves[s].mean_m[k]));
    if (pts.size() >= 2) cv::polylines(img, pts, false, colour, 2, cv::LINE_AA);
    const cv::Point legend(kW - kRight - 260, kTop + 16 + 18 * static_cast<int>(s));
    cv::line(img, legend, legend + cv::Point(25, 0), colour, 2);
    cv::putText(img, curves[s].name, legend + cv::Point(32, 5), cv::FONT_HERSHEY_SIMPLEX, 0.42, cv::Scalar(0, 0, 0), 1);
  }
  try {
    if (!cv::imwrite(path, img)) return InternalError(path + ": could not write the PNG");
  } catch (const cv::Exception& e) {
    return InternalError(path + ": " + e.what());
  }
  return Status::Ok();
}

}  // namespace mapserver::eval
