// Road / non-road classification of LiDAR scans (thesis ch. 3.3.3, eq. 3.2): the per-cell
// features of road_features.h and a boosted classifier (OpenCV ml::Boost, Real AdaBoost with
// depth-limited trees). p_road = 1 / (1 + exp(-2 F)) of the boosted sum F (Real AdaBoost's leaves
// are half log-odds, Friedman, Hastie & Tibshirani 2000), so p_road >= 0.5 exactly where the
// booster decides road; which sign of F means road is read from OpenCV's own decisions at training
// time. The sums of 100 trees are large: p_road is confident, not calibrated on held-out data.
//
// Model file: a cv::FileStorage map (".gz" at the end compresses) with `mapserver_road_classifier`
// {format_version, num_features, feature_names, the RoadGridOptions it was trained with, the link
// p = 1 / (1 + exp(a F + b)) as calibration_a, calibration_b} and `boost` (the OpenCV model). The
// grid options travel with the model, so a scan is always cut into the cells it was trained on.
//
// Thread-safety: Classify / PredictRoadProbability are const and may run concurrently;
// Train / Load build a new object.
#pragma once

#include <cstdint>
#include <memory>
#include <span>
#include <string>
#include <vector>

#include "server/core/localization/classified_grid.h"
#include "server/core/localization/road_features.h"
#include "common/pose.h"
#include "common/scan.h"
#include "common/status.h"

namespace mapserver::localization {

struct RoadBoostOptions {
  // Defaults chosen by leave-one-frame-out cross-validation on kitti00-semantic-mini (models/road/ROAD.md).
  int weak_count = 100;  // boosting rounds
  int max_depth = 3;     // depth of each weak tree
  double weight_trim_rate = 0.95;
  int min_samples_per_leaf = 50;
  // INVALID_ARGUMENT naming the field: weak_count in [1, 5000], max_depth in [1, 20],
  // weight_trim_rate in [0, 1], min_samples_per_leaf >= 1.
  Status Validate() const;
};

class RoadClassifier {
 public:
  ~RoadClassifier();
  RoadClassifier(RoadClassifier&&) noexcept;
  RoadClassifier& operator=(RoadClassifier&&) noexcept;

  // `features`: rows x kNumRoadFeatures row-major; `is_road`: per row 1 (road) or 0 (non-road).
  // `grid` is stored with the model. Errors: INVALID_ARGUMENT for bad sizes or options, or when
  // one class has no row.
  static StatusOr<RoadClassifier> Train(std::span<const float> features, std::span<const uint8_t> is_road,
                                        const RoadGridOptions& grid, const RoadBoostOptions& options);
  // NOT_FOUND when the file cannot be opened; INVALID_ARGUMENT when it is not a road classifier.
  static StatusOr<RoadClassifier> Load(const std::string& path);
  Status Save(const std::string& path) const;

  // Per row p(road) in [0, 1]. Empty when features.size() is not rows * kNumRoadFeatures.
  std::vector<float> PredictRoadProbability(std::span<const float> features) const;

  // Projects the scan into the model's grid (points_sensor through T_base_sensor, see
  // ComputeRoadFeatures) and classifies every cell with enough points; cells with too few points
  // are not in the result.
  StatusOr<ClassifiedGrid> Classify(std::span<const PointXYZI> points_sensor, const Transform3d& T_base_sensor,
                                    double timestamp_s = 0.0) const;
  StatusOr<ClassifiedGrid> Classify(const Scan& scan, const Transform3d& T_base_sensor) const {
    return Classify(scan.points_sensor, T_base_sensor, scan.timestamp_s);
  }

  const RoadGridOptions& grid_options() const;
  int weak_count() const;

 private:
  struct Impl;
  explicit RoadClassifier(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

// The shipped road model for a sensor of `sensor_rows` beams: `road_boost_<rows>rows.yml.gz` in
// `model_dir` where one was trained for that many (committed: 16, on scans DERIVED from the
// HDL-64; models/road/ROAD.md), else `road_boost.yml.gz`.
std::string RoadModelPathFor(const std::string& model_dir, int sensor_rows);

// The mount of the Velodyne HDL-64E in the KITTI car: 1.73 m above the road (KITTI setup), axes
// aligned with the car. The base frame here has its origin on the road under the sensor.
Transform3d KittiTBaseVelodyne();

}  // namespace mapserver::localization
