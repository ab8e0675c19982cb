#include "readers/kitti_boxes.h"

#include <algorithm>
#include <cmath>
#include <numbers>

#include "readers/file_util.h"

namespace mapserver::readers {
namespace {

constexpr size_t kObjectColumns = 15;  // type + 14 numbers

// Parses `type` and the 14 numbers (plus optional score) starting at tokens[first].
Status ParseObjectColumns(const std::string& name, const TextLine& line,
                          const std::vector<TextToken>& tokens, size_t first,
                          KittiObjectLabel* label) {
  const size_t n = tokens.size() - first;
  if (n != kObjectColumns && n != kObjectColumns + 1) {
    const uint64_t where = n < kObjectColumns ? line.offset + line.text.size()
                                              : tokens[first + kObjectColumns + 1].offset;
    return ErrorAtLine(n < kObjectColumns && !line.has_newline ? StatusCode::kDataLoss
                                                               : StatusCode::kInvalidArgument,
                       name, line.number, where,
                       "expected " + std::to_string(first + kObjectColumns) + " or " +
                           std::to_string(first + kObjectColumns + 1) + " columns, found " +
                           std::to_string(tokens.size()));
  }
  label->type = std::string(tokens[first].text);
  if (ParseDouble(label->type)) {
    return ErrorAtLine(StatusCode::kInvalidArgument, name, line.number, tokens[first].offset,
                       "expected an object type, found a number");
  }
  std::vector<double> v;
  const std::vector<TextToken> numbers(tokens.begin() + static_cast<std::ptrdiff_t>(first) + 1,
                                       tokens.end());
  MAPSERVER_RETURN_IF_ERROR(ParseDoublesOfLine(name, line, numbers, 0, &v));
  label->truncated = v[0];
  if (v[1] != std::round(v[1]) || std::abs(v[1]) > 1e6) {
    return ErrorAtLine(StatusCode::kInvalidArgument, name, line.number, numbers[1].offset,
                       "occluded must be an integer");
  }
  label->occluded = static_cast<int>(v[1]);
  label->alpha_rad = v[2];
  for (size_t i = 0; i < 4; ++i) label->bbox_px[i] = v[3 + i];
  label->height_m = v[7];
  label->width_m = v[8];
  label->length_m = v[9];
  label->location_rect = Eigen::Vector3d(v[10], v[11], v[12]);
  label->rotation_y_rad = v[13];
  if (v.size() > 14) label->score = v[14];
  return Status::Ok();
}

StatusOr<std::vector<KittiObjectLabel>> ParseLabels(std::string_view content,
                                                    const std::string& name, bool tracking) {
  using Result = StatusOr<std::vector<KittiObjectLabel>>;
  return GuardExceptions<Result>(name, [&]() -> Result {
    std::vector<KittiObjectLabel> labels;
    for (const TextLine& line : SplitLines(content)) {
      const std::vector<TextToken> tokens = line.Tokens();
      if (tokens.empty()) continue;
      KittiObjectLabel label;
      size_t first = 0;
      if (tracking) {
        const std::optional<int64_t> frame = ParseInt64(tokens[0].text);
        if (!frame || *frame < 0 || *frame > 100000000) {
          return ErrorAtLine(StatusCode::kInvalidArgument, name, line.number, tokens[0].offset,
                             "expected a frame number");
        }
        if (tokens.size() < 2) {
          return ErrorAtLine(line.has_newline ? StatusCode::kInvalidArgument : StatusCode::kDataLoss,
                             name, line.number, line.offset + line.text.size(),
                             "line ends after the frame number");
        }
        const std::optional<int64_t> track = ParseInt64(tokens[1].text);
        if (!track || *track < -1 || *track > 100000000) {
          return ErrorAtLine(StatusCode::kInvalidArgument, name, line.number, tokens[1].offset,
                             "expected a track id (-1 for DontCare)");
        }
        label.frame = static_cast<int>(*frame);
        label.track_id = static_cast<int>(*track);
        first = 2;
      }
      if (tokens.size() <= first) {
        return ErrorAtLine(StatusCode::kDataLoss, name, line.number, line.offset + line.text.size(),
                           "line ends before the object type");
      }
      MAPSERVER_RETURN_IF_ERROR(ParseObjectColumns(name, line, tokens, first, &label));
      labels.push_back(std::move(label));
    }
    return labels;
  });
}

}  // namespace

StatusOr<std::vector<KittiObjectLabel>> ParseKittiObjectLabels(std::string_view content,
                                                              const std::string& name) {
  return ParseLabels(content, name, /*tracking=*/false);
}

StatusOr<std::vector<KittiObjectLabel>> ReadKittiObjectLabels(const std::string& path) {
  StatusOr<std::string> content = ReadFileToString(path);
  if (!content.ok()) return content.status();
  return ParseKittiObjectLabels(*content, path);
}

StatusOr<std::vector<KittiObjectLabel>> ParseKittiTrackingLabels(std::string_view content,
                                                                const std::string& name) {
  return ParseLabels(content, name, /*tracking=*/true);
}

StatusOr<std::vector<KittiObjectLabel>> ReadKittiTrackingLabels(const std::string& path) {
  StatusOr<std::string> content = ReadFileToString(path);
  if (!content.ok()) return content.status();
  return ParseKittiTrackingLabels(*content, path);
}

std::vector<KittiObjectLabel> LabelsOfFrame(const std::vector<KittiObjectLabel>& labels, int frame) {
  std::vector<KittiObjectLabel> out;
  for (const KittiObjectLabel& l : labels) {
    if (l.frame == frame) out.push_back(l);
  }
  return out;
}

Eigen::Vector3d BoxCenterRect(const KittiObjectLabel& label) {
  return label.location_rect - Eigen::Vector3d(0.0, label.height_m / 2.0, 0.0);
}

BoxVelo BoxToVelodyne(const KittiObjectLabel& label, const KittiCalib& calib) {
  BoxVelo box;
  box.center_velo = calib.T_velo_rect() * BoxCenterRect(label);
  box.yaw_rad = -label.rotation_y_rad - std::numbers::pi / 2.0;
  box.yaw_rad = std::atan2(std::sin(box.yaw_rad), std::cos(box.yaw_rad));
  box.length_m = label.length_m;
  box.width_m = label.width_m;
  box.height_m = label.height_m;
  return box;
}

BoxPointTester::BoxPointTester(const KittiObjectLabel& label, const KittiCalib& calib,
                               double grow_m)
    : half_length_m_(std::max(0.0, label.length_m + grow_m) / 2.0),
      half_width_m_(std::max(0.0, label.width_m + grow_m) / 2.0),
      height_m_(label.height_m) {
  // Box-local coordinates: p_local = Ry(rotation_y)^T · (p_rect - location); the box spans
  // x in [-l/2, l/2], y in [-h, 0] (y down, origin at the bottom), z in [-w/2, w/2].
  const double c = std::cos(label.rotation_y_rad);
  const double s = std::sin(label.rotation_y_rad);
  Eigen::Matrix3d Ry;
  Ry << c, 0.0, s, 0.0, 1.0, 0.0, -s, 0.0, c;
  Eigen::Affine3d T_box_rect = Eigen::Affine3d::Identity();
  T_box_rect.linear() = Ry.transpose();
  T_box_rect.translation() = -(Ry.transpose() * label.location_rect);
  T_box_velo_ = (T_box_rect * calib.T_rect_velo()).matrix().topRows<3>();
}

bool BoxPointTester::Contains(const Eigen::Vector3d& point_velo) const {
  const Eigen::Vector3d p = T_box_velo_.leftCols<3>() * point_velo + T_box_velo_.col(3);
  return std::abs(p.x()) <= half_length_m_ && std::abs(p.z()) <= half_width_m_ && p.y() <= 0.0 &&
         p.y() >= -height_m_;
}

bool PointInBox(const Eigen::Vector3d& point_velo, const KittiObjectLabel& label,
                const KittiCalib& calib, double grow_m) {
  if (label.IsDontCare() || !label.HasBox3d()) return false;
  return BoxPointTester(label, calib, grow_m).Contains(point_velo);
}

std::vector<int> LabelPointsWithBoxes(const Scan& scan, const std::vector<KittiObjectLabel>& boxes,
                                      const KittiCalib& calib, double grow_m) {
  std::vector<int> index(scan.size(), -1);
  std::vector<std::pair<int, BoxPointTester>> testers;
  for (size_t b = 0; b < boxes.size(); ++b) {
    if (boxes[b].IsDontCare() || !boxes[b].HasBox3d()) continue;
    testers.emplace_back(static_cast<int>(b), BoxPointTester(boxes[b], calib, grow_m));
  }
  if (testers.empty()) return index;
  for (size_t i = 0; i < scan.size(); ++i) {
    const PointXYZI& p = scan.points_sensor[i];
    const Eigen::Vector3d point(static_cast<double>(p.x), static_cast<double>(p.y), static_cast<double>(p.z));
    for (const auto& [b, tester] : testers) {
      if (tester.Contains(point)) {
        index[i] = b;
        break;
      }
    }
  }
  return index;
}

bool ProjectToImage2(const Eigen::Vector3d& point_velo, const KittiCalib& calib, double* u_px,
                     double* v_px) {
  const Eigen::Vector3d p_rect = calib.T_rect_velo() * point_velo;
  if (!(p_rect.z() > 0.0)) return false;
  const Eigen::Vector3d uvw = calib.P[2] * p_rect.homogeneous();
  if (!(uvw.z() > 0.0)) return false;
  *u_px = uvw.x() / uvw.z();
  *v_px = uvw.y() / uvw.z();
  return true;
}

bool InCameraFov(const Eigen::Vector3d& point_velo, const KittiCalib& calib, int image_w,
                 int image_h) {
  double u = 0.0;
  double v = 0.0;
  if (!ProjectToImage2(point_velo, calib, &u, &v)) return false;
  return u >= 0.0 && u < image_w && v >= 0.0 && v < image_h;
}

bool IsMovableKittiType(std::string_view type) {
  static constexpr std::string_view kTypes[] = {"Car",     "Van",     "Truck", "Pedestrian",
                                                "Person_sitting", "Cyclist", "Tram",  "Misc"};
  return std::find(std::begin(kTypes), std::end(kTypes), type) != std::end(kTypes);
}

std::map<int, TrackMotion> ClassifyTracks(const std::vector<KittiObjectLabel>& tracking_labels,
                                          const KittiCalib& calib,
                                          const std::vector<Transform3d>& T_world_velo,
                                          const std::vector<double>& frame_times_s,
                                          const TrackClassifierOptions& options) {
  struct Observation {
    double t_s;
    Eigen::Vector2d xy_world;
    int frame;
  };
  std::map<int, std::vector<Observation>> observations;
  std::map<int, TrackMotion> tracks;
  const Eigen::Affine3d T_velo_rect = calib.T_velo_rect();
  for (const KittiObjectLabel& label : tracking_labels) {
    if (label.IsDontCare() || label.track_id < 0 || !label.HasBox3d()) continue;
    if (label.frame < 0 || static_cast<size_t>(label.frame) >= T_world_velo.size()) continue;
    const size_t f = static_cast<size_t>(label.frame);
    const double t = f < frame_times_s.size() ? frame_times_s[f] : label.frame * options.frame_period_s;
    const Eigen::Vector3d c_world = T_world_velo[f] * (T_velo_rect * BoxCenterRect(label));
    observations[label.track_id].push_back({t, c_world.head<2>(), label.frame});
    TrackMotion& track = tracks[label.track_id];
    track.track_id = label.track_id;
    if (track.type.empty()) track.type = label.type;
  }
  for (auto& [id, obs] : observations) {
    std::sort(obs.begin(), obs.end(),
              [](const Observation& a, const Observation& b) { return a.t_s < b.t_s; });
    TrackMotion& track = tracks[id];
    track.first_frame = obs.front().frame;
    track.last_frame = obs.back().frame;
    track.num_observations = obs.size();
    track.duration_s = obs.back().t_s - obs.front().t_s;
    for (const Observation& o : obs) {
      track.max_displacement_m = std::max(track.max_displacement_m, (o.xy_world - obs.front().xy_world).norm());
    }
    std::vector<double> speeds;
    size_t j = 0;
    for (size_t i = 0; i < obs.size(); ++i) {
      j = std::max(j, i + 1);
      while (j < obs.size() && obs[j].t_s - obs[i].t_s < options.window_s - 1e-6) ++j;
      if (j >= obs.size()) break;
      speeds.push_back((obs[j].xy_world - obs[i].xy_world).norm() / (obs[j].t_s - obs[i].t_s));
    }
    if (!speeds.empty()) {
      std::nth_element(speeds.begin(), speeds.begin() + static_cast<std::ptrdiff_t>(speeds.size() / 2),
                       speeds.end());
      track.speed_mps = speeds[speeds.size() / 2];
    } else if (track.duration_s > 0.0) {
      track.speed_mps = (obs.back().xy_world - obs.front().xy_world).norm() / track.duration_s;
    }
    track.moving = track.speed_mps > options.moving_speed_mps;
  }
  return tracks;
}

FrameDynamicLabels LabelTrackingFrame(const Scan& scan,
                                      const std::vector<KittiObjectLabel>& frame_labels,
                                      const KittiCalib& calib,
                                      const std::map<int, TrackMotion>& tracks, double grow_m) {
  FrameDynamicLabels out;
  out.type.assign(scan.size(), DynamicType::kStatic);
  out.ignore.assign(scan.size(), 0);
  out.in_camera_fov.assign(scan.size(), 0);
  out.box_index = LabelPointsWithBoxes(scan, frame_labels, calib, grow_m);
  std::vector<DynamicType> box_type(frame_labels.size(), DynamicType::kStatic);
  std::vector<size_t> dont_care;
  for (size_t b = 0; b < frame_labels.size(); ++b) {
    const KittiObjectLabel& label = frame_labels[b];
    if (label.IsDontCare()) {
      dont_care.push_back(b);
      continue;
    }
    const auto it = tracks.find(label.track_id);
    if (it != tracks.end() && it->second.moving) {
      box_type[b] = DynamicType::kMoving;
    } else if (IsMovableKittiType(label.type)) {
      box_type[b] = DynamicType::kMovable;
    }
  }
  const Eigen::Affine3d T_rect_velo = calib.T_rect_velo();
  for (size_t i = 0; i < scan.size(); ++i) {
    if (out.box_index[i] >= 0) out.type[i] = box_type[static_cast<size_t>(out.box_index[i])];
    const PointXYZI& p = scan.points_sensor[i];
    const Eigen::Vector3d p_rect =
        T_rect_velo * Eigen::Vector3d(static_cast<double>(p.x), static_cast<double>(p.y), static_cast<double>(p.z));
    if (!(p_rect.z() > 0.0)) continue;
    const Eigen::Vector3d uvw = calib.P[2] * p_rect.homogeneous();
    if (!(uvw.z() > 0.0)) continue;
    const double u = uvw.x() / uvw.z();
    const double v = uvw.y() / uvw.z();
    out.in_camera_fov[i] = u >= 0.0 && u < kKittiImageWidthPx && v >= 0.0 && v < kKittiImageHeightPx;
    for (size_t b : dont_care) {
      const auto& box = frame_labels[b].bbox_px;
      if (u >= box[0] && u <= box[2] && v >= box[1] && v <= box[3]) {
        out.ignore[i] = 1;
        break;
      }
    }
  }
  return out;
}

}  // namespace mapserver::readers
