#include "client/rosbag_replay_source.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <map>
#include <optional>
#include <utility>
#include <vector>

#include "readers/rosbag/ros2_bag.h"
#include "readers/rosbag/ros_bag.h"
#include "readers/rosbag/ros_bag_io.h"

namespace mapserver::client {
namespace {

namespace fs = std::filesystem;
using readers::rosbag_io::BagFile;
using readers::rosbag_io::BagReader;
using readers::rosbag_io::BagFix;
using readers::rosbag_io::BagOrientation;
using readers::rosbag_io::BagTopic;
using readers::rosbag_io::BagTransform;

constexpr const char* kPointCloud2 = readers::rosbag_io::kPointCloud2Type;
constexpr const char* kOdometry = readers::rosbag_io::kOdometryType;
constexpr const char* kNavSatFix = readers::rosbag_io::kNavSatFixType;
constexpr const char* kImu = readers::rosbag_io::kImuType;
constexpr const char* kTfMessage = readers::rosbag_io::kTfMessageType;

// Poses by stamp, sorted.
struct PoseTrack {
  std::vector<double> stamps_s;
  std::vector<Transform3d> poses;

  bool empty() const { return stamps_s.empty(); }

  // The pose at `t`: interpolated between the messages around it when the nearer lies within
  // `tolerance_s`; the first / last when `t` is outside the track by at most `tolerance_s`.
  std::optional<Transform3d> At(double t, double tolerance_s) const {
    if (stamps_s.empty()) return std::nullopt;
    const auto it = std::lower_bound(stamps_s.begin(), stamps_s.end(), t);
    const auto after = static_cast<size_t>(it - stamps_s.begin());
    if (after == 0) {
      if (stamps_s.front() - t > tolerance_s) return std::nullopt;
      return poses.front();
    }
    if (after == stamps_s.size()) {
      if (t - stamps_s.back() > tolerance_s) return std::nullopt;
      return poses.back();
    }
    const size_t before = after - 1;
    const double t0 = stamps_s[before], t1 = stamps_s[after];
    if (std::min(t - t0, t1 - t) > tolerance_s) return std::nullopt;
    if (t1 == t) return poses[after];
    const double w = (t - t0) / (t1 - t0);
    const Eigen::Quaterniond q0(poses[before].linear()), q1(poses[after].linear());
    Transform3d T = Transform3d::Identity();
    T.linear() = q0.slerp(w, q1).toRotationMatrix();
    T.translation() = (1.0 - w) * poses[before].translation() + w * poses[after].translation();
    return T;
  }
};

// Sorts a track by stamp (bags are in record order, which need not be stamp order).
PoseTrack SortedTrack(std::vector<std::pair<double, Transform3d>> entries) {
  std::stable_sort(entries.begin(), entries.end(), [](const auto& a, const auto& b) { return a.first < b.first; });
  PoseTrack track;
  for (auto& [t, T] : entries) {
    track.stamps_s.push_back(t);
    track.poses.push_back(T);
  }
  return track;
}

// The topic of `type` to use: `chosen` (which must exist and have that type), or the bag's only
// one; "" when the bag has none. `flag` names the option in errors.
StatusOr<std::string> PickTopic(const std::vector<BagTopic>& topics, const std::string& chosen, const std::string& type,
                                const std::string& flag, const std::string& path) {
  if (!chosen.empty()) {
    for (const BagTopic& t : topics) {
      if (t.name != chosen) continue;
      if (t.type != type) {
        return InvalidArgumentError(flag + " " + chosen + ": is a " + t.type + " topic, expected a " + type);
      }
      return chosen;
    }
    return NotFoundError(flag + " " + chosen + ": no such topic in " + path);
  }
  std::vector<std::string> of_type;
  for (const BagTopic& t : topics) {
    if (t.type == type) of_type.push_back(t.name);
  }
  if (of_type.empty()) return std::string();
  if (of_type.size() > 1) {
    std::string names;
    for (const std::string& n : of_type) names += (names.empty() ? "" : ", ") + n;
    return InvalidArgumentError(path + " has " + std::to_string(of_type.size()) + " " + type + " topics (" + names +
                                "): choose one with " + flag);
  }
  return of_type.front();
}

bool HasTopic(const std::vector<BagTopic>& topics, const std::string& name, const std::string& type) {
  return std::any_of(topics.begin(), topics.end(), [&](const BagTopic& t) { return t.name == name && t.type == type; });
}

// "12.345 s" with `decimals` digits after the point.
std::string SecondsText(double seconds, int decimals) {
  char text[64];
  std::snprintf(text, sizeof text, "%.*f s", decimals, seconds);
  return text;
}

// The static transforms (/tf_static), child -> (parent, T_parent_child).
using StaticTree = std::map<std::string, std::pair<std::string, Transform3d>>;

// T_ancestor_descendant along the static tree; nullopt when `ancestor` is not above
// `descendant` (the identity when they are the same frame).
std::optional<Transform3d> StaticChain(const StaticTree& tree, const std::string& ancestor,
                                       const std::string& descendant) {
  Transform3d T = Transform3d::Identity();
  std::string frame = descendant;
  for (size_t depth = 0; depth <= tree.size(); ++depth) {
    if (frame == ancestor) return T;
    const auto it = tree.find(frame);
    if (it == tree.end()) return std::nullopt;
    T = it->second.second * T;
    frame = it->second.first;
  }
  return std::nullopt;  // a loop
}

struct BagFrame {
  size_t cloud_index = 0;
  double stamp_s = 0.0;
  Transform3d T_odom_base = Transform3d::Identity();
  std::optional<BagFix> fix;
  std::optional<Eigen::Matrix3d> R_enu_imu;
};

class RosBagSource : public ReplaySource {
 public:
  static StatusOr<std::unique_ptr<ReplaySource>> Open(const std::string& path, const ReplaySourceOptions& options);

  size_t size() const override { return frames_.size(); }

  ReplayPoseFrame pose_frame() const override { return pose_frame_; }

  std::optional<Geodetic> FixOf(size_t index) const override {
    if (index >= frames_.size() || !frames_[index].fix) return std::nullopt;
    const BagFix& f = *frames_[index].fix;
    return Geodetic{f.latitude_deg, f.longitude_deg, f.altitude_m};
  }

  StatusOr<ReplayFrame> ReadInMap(size_t index, const EnuMapFrame* map_frame) const override {
    if (index >= frames_.size()) {
      return OutOfRangeError("frame " + std::to_string(index) + ": the source has " + std::to_string(frames_.size()) +
                             " frames");
    }
    const BagFrame& frame = frames_[index];
    const std::string where = cloud_topic_ + " message " + std::to_string(frame.cloud_index);
    readers::rosbag_io::BagCloud cloud;
    std::string error;
    if (!bag_->ReadCloud(cloud_topic_, frame.cloud_index, &cloud, &error)) return DataLossError(error);
    StatusOr<Scan> scan = readers::ScanFromCloud(cloud, where);
    if (!scan.ok()) return scan.status();
    ReplayFrame out;
    out.scan = std::move(*scan);
    out.T_odom_base = frame.T_odom_base;
    out.T_base_sensor = T_base_sensor_;
    if (frame.fix && frame.fix->covariance_type > 0) {
      const double variance = 0.5 * (frame.fix->position_covariance[0] + frame.fix->position_covariance[4]);
      if (std::isfinite(variance) && variance > 0.0) {
        out.gnss = GnssFix{*FixOf(index), std::sqrt(variance)};
      }
    }
    if (pose_frame_ == ReplayPoseFrame::kMapEnu) {
      const EnuMapFrame* map = map_frame != nullptr ? map_frame : &*default_map_frame_;
      StatusOr<Transform3d> T_map_imu = map->T_map_base(*FixOf(index), *frame.R_enu_imu, where + " fix");
      if (!T_map_imu.ok()) return T_map_imu.status();
      out.T_map_sensor = *T_map_imu * T_imu_sensor_;
    } else if (pose_frame_ == ReplayPoseFrame::kSourceFrame) {
      out.T_map_sensor = frame.T_odom_base * T_base_sensor_;
    }
    return out;
  }

  std::string Describe() const override { return description_; }

 private:
  RosBagSource() = default;

  std::unique_ptr<BagReader> bag_;
  std::string cloud_topic_;
  std::vector<BagFrame> frames_;
  Transform3d T_base_sensor_ = Transform3d::Identity();
  Transform3d T_imu_sensor_ = Transform3d::Identity();
  ReplayPoseFrame pose_frame_ = ReplayPoseFrame::kNone;
  std::optional<EnuMapFrame> default_map_frame_;
  std::string description_;
};

StatusOr<std::unique_ptr<ReplaySource>> RosBagSource::Open(const std::string& path, const ReplaySourceOptions& options) {
  const RosBagInputs& in = options.bag;
  if (!std::isfinite(in.sync_tolerance_s) || in.sync_tolerance_s < 0.0) {
    return InvalidArgumentError("sync tolerance: expected a finite number >= 0 s, got " +
                                std::to_string(in.sync_tolerance_s));
  }
  std::unique_ptr<RosBagSource> source(new RosBagSource());
  std::string error;
  if (LooksLikeRosBag(path)) {
    source->bag_ = BagFile::Open(path, &error);
    if (!source->bag_) return NotFoundError(error);
  } else {
    StatusOr<std::unique_ptr<BagReader>> ros2 = readers::OpenRos2Bag(path);
    if (!ros2.ok()) return ros2.status();
    source->bag_ = std::move(*ros2);
  }
  BagReader& bag = *source->bag_;
  const std::vector<BagTopic> topics = bag.Topics();

  // Scans.
  StatusOr<std::string> cloud_topic = PickTopic(topics, in.cloud_topic, kPointCloud2, "--cloud-topic", path);
  if (!cloud_topic.ok()) return cloud_topic.status();
  if (cloud_topic->empty()) return NotFoundError(path + ": no sensor_msgs/PointCloud2 topic");
  source->cloud_topic_ = *cloud_topic;
  std::vector<double> cloud_stamps_s;
  if (!bag.ListClouds(*cloud_topic, &cloud_stamps_s, &error)) return DataLossError(error);
  if (cloud_stamps_s.empty()) return NotFoundError(*cloud_topic + ": no messages");
  readers::rosbag_io::BagCloud first_cloud;
  if (!bag.ReadCloud(*cloud_topic, 0, &first_cloud, &error)) return DataLossError(error);
  const std::string sensor_frame = first_cloud.frame;

  // Transforms.
  StaticTree tree;
  if (HasTopic(topics, "/tf_static", kTfMessage)) {
    std::vector<BagTransform> statics;
    if (!bag.ReadTransforms("/tf_static", &statics, &error)) return DataLossError(error);
    for (const BagTransform& t : statics) {
      StatusOr<Transform3d> T = readers::TransformOf(t, "/tf_static " + t.parent + " -> " + t.child);
      if (!T.ok()) return T.status();
      tree[t.child] = {t.parent, *T};
    }
  }
  std::vector<BagTransform> tf;
  if (HasTopic(topics, "/tf", kTfMessage) && !bag.ReadTransforms("/tf", &tf, &error)) return DataLossError(error);

  // Odometry: a nav_msgs/Odometry topic, else /tf into the base frame.
  StatusOr<std::string> odometry_topic = PickTopic(topics, in.odometry_topic, kOdometry, "--odom-topic", path);
  if (!odometry_topic.ok()) return odometry_topic.status();
  std::vector<BagTransform> odometry;
  std::string odometry_source;
  if (!odometry_topic->empty()) {
    if (!bag.ReadOdometry(*odometry_topic, &odometry, &error)) return DataLossError(error);
    odometry_source = *odometry_topic;
  } else if (!tf.empty()) {
    // The frame /tf moves that is the base: the one asked for, else the child whose static chain
    // reaches the sensor (or the sensor itself), with the most messages.
    std::map<std::string, size_t> children;
    for (const BagTransform& t : tf) {
      if (in.base_frame.empty() ? StaticChain(tree, t.child, sensor_frame).has_value() : t.child == in.base_frame) {
        ++children[t.child];
      }
    }
    if (!children.empty()) {
      const std::string child =
          std::max_element(children.begin(), children.end(), [](const auto& a, const auto& b) { return a.second < b.second; })
              ->first;
      for (const BagTransform& t : tf) {
        if (t.child == child) odometry.push_back(t);
      }
      odometry_source = "/tf";
    }
  }
  std::string odom_frame;
  std::string base_frame = in.base_frame;
  if (!odometry.empty()) {
    odom_frame = odometry.front().parent;
    if (base_frame.empty()) base_frame = odometry.front().child;
    odometry_source += " (" + odom_frame + " -> " + odometry.front().child + ")";
  }
  if (base_frame.empty()) base_frame = sensor_frame;
  std::optional<Transform3d> T_base_sensor = StaticChain(tree, base_frame, sensor_frame);
  if (!T_base_sensor) {
    return NotFoundError(path + ": no /tf_static transforms lead from the base frame '" + base_frame +
                         "' to the cloud's frame '" + sensor_frame + "' (set --base-frame, or add them)");
  }
  source->T_base_sensor_ = *T_base_sensor;
  std::vector<std::pair<double, Transform3d>> odometry_entries;
  for (const BagTransform& t : odometry) {
    const std::string where = odometry_source + " at " + SecondsText(t.stamp_s, 9);
    if (t.parent != odom_frame) {
      return InvalidArgumentError(where + ": odometry frame '" + t.parent + "', the first message's is '" + odom_frame +
                                  "'");
    }
    StatusOr<Transform3d> T_odom_child = readers::TransformOf(t, where);
    if (!T_odom_child.ok()) return T_odom_child.status();
    // The odometry's child frame is the base or above it in the static tree.
    std::optional<Transform3d> T_child_base = StaticChain(tree, t.child, base_frame);
    if (!T_child_base) {
      return NotFoundError(where + ": no /tf_static chain from its child frame '" + t.child + "' to the base frame '" +
                           base_frame + "'");
    }
    odometry_entries.emplace_back(t.stamp_s, *T_odom_child * *T_child_base);
  }
  const PoseTrack odometry_track = SortedTrack(std::move(odometry_entries));

  // GNSS and the INS orientation.
  StatusOr<std::string> fix_topic = PickTopic(topics, in.fix_topic, kNavSatFix, "--fix-topic", path);
  if (!fix_topic.ok()) return fix_topic.status();
  StatusOr<std::string> imu_topic = PickTopic(topics, in.imu_topic, kImu, "--imu-topic", path);
  if (!imu_topic.ok()) return imu_topic.status();
  std::vector<BagFix> fixes;
  if (!fix_topic->empty()) {
    std::vector<BagFix> all;
    if (!bag.ReadFixes(*fix_topic, &all, &error)) return DataLossError(error);
    for (BagFix& f : all) {
      if (f.status >= 0 && std::isfinite(f.latitude_deg) && std::isfinite(f.longitude_deg) && std::isfinite(f.altitude_m)) {
        fixes.push_back(std::move(f));
      }
    }
    std::stable_sort(fixes.begin(), fixes.end(), [](const BagFix& a, const BagFix& b) { return a.stamp_s < b.stamp_s; });
  }
  PoseTrack orientation_track;
  std::string imu_frame;
  if (!imu_topic->empty()) {
    std::vector<BagOrientation> all;
    if (!bag.ReadOrientations(*imu_topic, &all, &error)) return DataLossError(error);
    std::vector<std::pair<double, Transform3d>> entries;
    for (const BagOrientation& o : all) {
      if (o.orientation_covariance_0 == -1.0) continue;  // REP 145: no orientation
      BagTransform as_transform;
      as_transform.rotation_xyzw = o.rotation_xyzw;
      StatusOr<Transform3d> R = readers::TransformOf(as_transform, *imu_topic + " at " + SecondsText(o.stamp_s, 9));
      if (!R.ok()) return R.status();
      if (imu_frame.empty()) imu_frame = o.frame;
      entries.emplace_back(o.stamp_s, *R);
    }
    orientation_track = SortedTrack(std::move(entries));
  }
  const bool enu = options.poses != ReplayPoses::kOdometry && !fixes.empty() && !orientation_track.empty();
  if (enu) {
    std::optional<Transform3d> T_imu_sensor = StaticChain(tree, imu_frame, sensor_frame);
    if (!T_imu_sensor) {
      return NotFoundError(path + ": no /tf_static transforms lead from the IMU's frame '" + imu_frame +
                           "' to the cloud's frame '" + sensor_frame + "'");
    }
    source->T_imu_sensor_ = *T_imu_sensor;
    source->pose_frame_ = ReplayPoseFrame::kMapEnu;
  } else if (options.poses == ReplayPoses::kProvided) {
    if (odometry_track.empty()) {
      return InvalidArgumentError("--poses provided: " + path +
                                  " has neither GNSS fixes with an IMU orientation nor odometry to send as poses");
    }
    source->pose_frame_ = ReplayPoseFrame::kSourceFrame;
  }

  // Frames: the clouds with what they need.
  const double tol = in.sync_tolerance_s;
  size_t no_odometry = 0, no_fix = 0, no_orientation = 0;
  for (size_t i = 0; i < cloud_stamps_s.size(); ++i) {
    BagFrame frame;
    frame.cloud_index = i;
    frame.stamp_s = cloud_stamps_s[i];
    if (!odometry_track.empty()) {
      std::optional<Transform3d> T = odometry_track.At(frame.stamp_s, tol);
      if (!T) {
        ++no_odometry;
        continue;
      }
      frame.T_odom_base = *T;
    }
    if (!fixes.empty()) {
      auto nearest = std::lower_bound(fixes.begin(), fixes.end(), frame.stamp_s,
                                      [](const BagFix& f, double t) { return f.stamp_s < t; });
      if (nearest == fixes.end() ||
          (nearest != fixes.begin() && frame.stamp_s - std::prev(nearest)->stamp_s < nearest->stamp_s - frame.stamp_s)) {
        --nearest;
      }
      if (std::abs(nearest->stamp_s - frame.stamp_s) <= tol) frame.fix = *nearest;
    }
    if (enu) {
      if (!frame.fix) {
        ++no_fix;
        continue;
      }
      std::optional<Transform3d> R = orientation_track.At(frame.stamp_s, tol);
      if (!R) {
        ++no_orientation;
        continue;
      }
      frame.R_enu_imu = R->linear();
    }
    source->frames_.push_back(std::move(frame));
  }
  if (source->frames_.empty()) {
    return NotFoundError(path + ": none of the " + std::to_string(cloud_stamps_s.size()) + " clouds of " + *cloud_topic +
                         " has its data within " + SecondsText(tol, 3) + " (" + std::to_string(no_odometry) +
                         " without odometry, " + std::to_string(no_fix) + " without a GNSS fix, " +
                         std::to_string(no_orientation) + " without an IMU orientation)");
  }
  if (enu) {
    StatusOr<EnuMapFrame> frame = EnuMapFrame::AtOrigin(*source->FixOf(0), *fix_topic);
    if (!frame.ok()) return frame.status();
    source->default_map_frame_ = std::move(*frame);
  }

  std::string d = bag.Format() + " bag " + fs::path(fs::path(path).lexically_normal()).filename().string() + " (" + std::to_string(source->frames_.size()) +
                  " scans of " + *cloud_topic + ", frame " + sensor_frame;
  const size_t skipped = cloud_stamps_s.size() - source->frames_.size();
  if (skipped > 0) {
    std::vector<std::string> reasons;
    if (no_odometry > 0) reasons.push_back(std::to_string(no_odometry) + " without odometry");
    if (no_fix > 0) reasons.push_back(std::to_string(no_fix) + " without a GNSS fix");
    if (no_orientation > 0) reasons.push_back(std::to_string(no_orientation) + " without an IMU orientation");
    std::string joined;
    for (const std::string& r : reasons) joined += (joined.empty() ? "" : ", ") + r;
    d += "; " + std::to_string(skipped) + " clouds left out: " + joined + " within " + SecondsText(tol, 3);
  }
  d += "), ";
  switch (source->pose_frame_) {
    case ReplayPoseFrame::kMapEnu:
      d += "poses provided (" + *fix_topic + " + " + *imu_topic + ", converted into the map's ENU frame)";
      break;
    case ReplayPoseFrame::kSourceFrame:
      d += "poses provided (the odometry " + odometry_source + ", in the bag's own frame; not ENU)";
      break;
    case ReplayPoseFrame::kNone:
      d += odometry_track.empty() ? "no poses (identity odometry)" : "odometry only";
      break;
  }
  if (!odometry_track.empty()) d += ", odometry " + odometry_source;
  d += ", base frame " + base_frame;
  d += fixes.empty() ? ", no GNSS" : ", GNSS fixes (" + *fix_topic + ")";
  source->description_ = std::move(d);
  return std::unique_ptr<ReplaySource>(std::move(source));
}

}  // namespace

bool LooksLikeRosBag(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  char magic[13] = {};
  in.read(magic, 13);
  return in.gcount() == 13 && std::string(magic, 13) == "#ROSBAG V2.0\n";
}

StatusOr<std::unique_ptr<ReplaySource>> OpenRosBagSource(const std::string& path, const ReplaySourceOptions& options) {
  return RosBagSource::Open(path, options);
}

}  // namespace mapserver::client
