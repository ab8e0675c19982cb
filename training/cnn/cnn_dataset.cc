#include "training/cnn/cnn_dataset.h"

#include "server/core/dynamics/motion_prior.h"

namespace mapserver::training {

std::vector<std::vector<float>> MotionPerPointInTimeOrder(const std::vector<readers::LabelledScan>& scans,
                                                          const dynamics::RangeImageConfig& config) {
  dynamics::MotionPrior prior(dynamics::MotionPriorOptions{}, config);
  std::vector<std::vector<float>> out;
  out.reserve(scans.size());
  for (const readers::LabelledScan& scan : scans) {
    auto image = dynamics::ProjectToRangeImage(scan.points_sensor, config);
    if (!image.ok()) {
      out.emplace_back(scan.points_sensor.size(), 0.f);
      continue;
    }
    dynamics::DynamicsFrame frame;
    frame.points_sensor = scan.points_sensor;
    frame.T_map_sensor = scan.T_map_sensor;
    frame.has_pose = scan.has_pose;
    frame.timestamp_s = scan.timestamp_s;
    const std::vector<float> pixels = prior.ScorePixels(frame, *image);
    out.push_back(dynamics::MotionPrior::PerPoint(*image, pixels));
  }
  return out;
}

StatusOr<CnnSample> BuildCnnSample(const readers::LabelledScan& scan, const std::vector<float>& motion_per_point,
                                   const Eigen::Vector3d& origin_shift_sensor_m,
                                   const dynamics::RangeImageConfig& config) {
  const size_t n = scan.points_sensor.size();
  if (motion_per_point.size() != n || scan.truth.size() != n || scan.labelled.size() != n) {
    return InvalidArgumentError("cnn sample: motion, truth and labelled must have one entry per point");
  }
  // Points seen from the shifted origin: p - shift (the sensor stands at `shift`).
  std::vector<PointXYZI> shifted(scan.points_sensor.begin(), scan.points_sensor.end());
  const auto dx = static_cast<float>(origin_shift_sensor_m.x());
  const auto dy = static_cast<float>(origin_shift_sensor_m.y());
  const auto dz = static_cast<float>(origin_shift_sensor_m.z());
  for (PointXYZI& p : shifted) {
    p.x -= dx;
    p.y -= dy;
    p.z -= dz;
  }
  auto image = dynamics::ProjectToRangeImage(shifted, config);
  if (!image.ok()) return image.status();
  CnnSample sample;
  sample.image = std::move(image).value();
  const size_t pixels = sample.image.pixels();
  sample.motion_pixels.assign(pixels, 0.f);
  sample.labels.assign(pixels, kIgnoreLabel);
  for (size_t px = 0; px < pixels; ++px) {
    const int32_t owner = sample.image.point_of_pixel[px];
    if (owner < 0) continue;
    const auto i = static_cast<size_t>(owner);
    sample.motion_pixels[px] = motion_per_point[i];
    if (scan.labelled[i]) sample.labels[px] = static_cast<uint8_t>(scan.truth[i]);
  }
  return sample;
}

std::vector<float> ExportPlanes(const CnnSample& s) {
  std::vector<float> planes;
  planes.reserve(kCnnExportChannels.size() * s.image.pixels());
  for (const std::vector<float>* plane :
       {&s.image.range_diff, &s.image.intensity, &s.image.height_m, &s.image.range_m, &s.motion_pixels}) {
    planes.insert(planes.end(), plane->begin(), plane->end());
  }
  return planes;
}

readers::LabelledScan KeepEveryNthRing(const readers::LabelledScan& scan, int keep_every, const dynamics::RangeImageConfig& hdl64) {
  readers::LabelledScan out = scan;
  out.points_sensor.clear();
  out.truth.clear();
  out.labelled.clear();
  out.object.clear();
  out.probabilities.clear();
  for (const size_t i : dynamics::PointsOfEveryNthRow(scan.points_sensor, keep_every, hdl64)) {
    out.points_sensor.push_back(scan.points_sensor[i]);
    if (i < scan.truth.size()) out.truth.push_back(scan.truth[i]);
    if (i < scan.labelled.size()) out.labelled.push_back(scan.labelled[i]);
    if (i < scan.object.size()) out.object.push_back(scan.object[i]);
    if (i < scan.probabilities.size()) out.probabilities.push_back(scan.probabilities[i]);
  }
  return out;
}

}  // namespace mapserver::training
