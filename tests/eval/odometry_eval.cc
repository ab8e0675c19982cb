#include "tests/eval/odometry_eval.h"

#include <algorithm>
#include <cmath>
#include <numbers>

namespace mapserver::eval {

TrajectoryErrors CompareTrajectories(const std::vector<Transform3d>& truth, const std::vector<Transform3d>& estimate,
                                     const std::vector<double>& lengths_m) {
  TrajectoryErrors out;
  const size_t n = std::min(truth.size(), estimate.size());
  if (n == 0) return out;
  std::vector<double> along(n, 0.0);  // distance along the true path
  for (size_t i = 1; i < n; ++i) {
    along[i] = along[i - 1] + (truth[i].translation() - truth[i - 1].translation()).norm();
  }
  out.length_m = along[n - 1];
  double t_sum = 0.0, r_sum = 0.0;
  size_t all = 0;
  for (const double length : lengths_m) {
    SegmentErrors s;
    s.length_m = length;
    for (size_t first = 0; first < n; ++first) {
      const auto last_it = std::lower_bound(along.begin() + static_cast<long>(first), along.end(), along[first] + length);
      if (last_it == along.end()) break;
      const auto last = static_cast<size_t>(last_it - along.begin());
      const Transform3d true_motion = truth[first].inverse() * truth[last];
      const Transform3d estimated_motion = estimate[first].inverse() * estimate[last];
      const Transform3d error = true_motion.inverse() * estimated_motion;
      s.translation_pct += 100.0 * error.translation().norm() / length;
      s.rotation_deg_per_m += Eigen::AngleAxisd(error.linear()).angle() * 180.0 / std::numbers::pi / length;
      ++s.segments;
    }
    if (s.segments == 0) continue;
    t_sum += s.translation_pct;
    r_sum += s.rotation_deg_per_m;
    all += s.segments;
    s.translation_pct /= static_cast<double>(s.segments);
    s.rotation_deg_per_m /= static_cast<double>(s.segments);
    out.by_length.push_back(s);
  }
  if (all > 0) {
    out.translation_pct = t_sum / static_cast<double>(all);
    out.rotation_deg_per_m = r_sum / static_cast<double>(all);
  }
  const Transform3d align = truth[0] * estimate[0].inverse();
  double sum = 0.0;
  for (size_t i = 0; i < n; ++i) {
    const double e = ((align * estimate[i]).translation() - truth[i].translation()).norm();
    sum += e;
    out.max_position_error_m = std::max(out.max_position_error_m, e);
    if (i + 1 == n) out.end_position_error_m = e;
  }
  out.mean_position_error_m = sum / static_cast<double>(n);
  return out;
}

std::vector<Transform3d> ChainWithDrift(const std::vector<Transform3d>& truth, const SyntheticDrift& drift) {
  std::vector<Transform3d> out;
  if (truth.empty()) return out;
  out.push_back(truth.front());
  for (size_t i = 1; i < truth.size(); ++i) {
    Transform3d motion = truth[i - 1].inverse() * truth[i];
    const double step_m = motion.translation().norm();
    motion.translation() *= 1.0 + drift.scale_error;
    const double yaw = drift.yaw_deg_per_100m * step_m / 100.0 * std::numbers::pi / 180.0;
    motion.linear() = Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitZ()).toRotationMatrix() * motion.linear();
    out.push_back(out.back() * motion);
  }
  return out;
}

}  // namespace mapserver::eval
