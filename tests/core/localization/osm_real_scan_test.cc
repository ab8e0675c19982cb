// The sensor model of eq. 3.3–3.7 on REAL classified scans (issue 6, last bullet of "What it must
// show"): the six kitti00-semantic-mini Velodyne scans (KITTI odometry seq 00, frames 0-5 = the
// first frames of raw drive 2011_10_03_drive_0027), classified by the committed road model, scored
// against the distance field (vehicle layer, 0.5 m) of the real Karlsruhe OSM extract at their
// OXTS GPS poses, at those poses shifted by 5 m in 8 map directions and rotated by ±20°.
//
// Poses: map origin = the first OXTS record (local ENU, GeographicLib). The classifier's base
// frame is KittiTBaseVelodyne() (origin on the road under the Velodyne, axes of the car), so the
// GPS pose of the base is the IMU fix moved by the KITTI raw lever arm IMU -> Velodyne in the car's
// x-y plane: 0.81 m forward, 0.32 m right (Tr_imu_to_velo t = (-0.809, 0.320, -0.800), rotation
// within 0.015 rad of identity, as in ../shared/data/kitti-tracking-0000/calib). Yaw = the OXTS
// yaw (0 = east, counter-clockwise), the map frame's convention. Every cell is scored
// (max_cells = 0), so the scores are deterministic.
//
// What the extract lacks: the car stands at the end of the only mapped road there (Neckarstraße,
// OSM way 30982311, ends 1.1 m from fix 0; the fixes lie west of the extract's bbox, lon < 8.3935,
// where only ways crossing the bbox are present). The scan sees a junction behind the car whose
// other arms are not in the map. Its road cells behind the car therefore pay the full road cost
// at the true pose, and a pose moved forward along the mapped road pays less: on the full scan the
// shifts within 45° of the heading beat the GPS pose (margins towards 45°: -10.6 to -11.9, towards
// 90°: -0.9 to -5.2, measured on frames 0-5). The first test scores the cells ahead of the car
// (x_base >= 0), where the map has the road, and asserts all 8 shifts and both rotations on all 6
// frames; the second scores the full scan, asserts the rotations and the 6 shifts not along the
// heading, and asserts the missing-map explanation itself.
// Measured margins ahead of the car (printed; log-likelihood units): rotations 22.2-27.6, shifts
// off the road axis 3.3-21.7, but along the road only 1.06-2.34 (forward, 45°: 14.6° off the
// heading) and 2.22-3.40 (backward, 225°); a search finds poses 7-9 m along the road within 0.5 of
// the GPS score. A straight road fixes the along-track position only weakly (without the lever arm
// frame 5 ties at 45°: -0.02).
// Margins printed per frame: LogLikelihood(GPS) − LogLikelihood(perturbed) (positive: GPS better).
#include <gtest/gtest.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <cstdio>
#include <optional>
#include <random>
#include <string>
#include <vector>

#include "readers/kitti_oxts.h"
#include "readers/kitti_velodyne.h"
#include "server/core/localization/distance_field.h"
#include "server/core/localization/geo_projection.h"
#include "server/core/localization/osm_import.h"
#include "server/core/localization/particle_filter.h"
#include "server/core/localization/road_classifier.h"
#include "tests/testdata/testdata.h"

namespace mapserver::localization {
namespace {

constexpr double kPi = 3.14159265358979323846;
constexpr int kFrames = 6;
constexpr double kShiftM = 5.0;
constexpr double kRotationRad = 20.0 * kPi / 180.0;
// KITTI raw Tr_imu_to_velo: the Velodyne sits 0.809 m ahead of and 0.320 m to the right of the
// OXTS IMU (and 0.80 m above it; the height does not enter the 2D pose).
constexpr double kVeloAheadOfImuM = 0.8086759;
constexpr double kVeloLeftOfImuM = -0.3195559;

const std::string kModel = std::string(MAPSERVER_MODEL_DIR) + "/road/road_boost.yml.gz";

// The GPS pose of the base (under the Velodyne) from an OXTS record; without the lever arm the
// IMU position itself.
Pose2d GpsBasePose(const GeoProjection& projection, const readers::OxtsRecord& r,
                   bool with_lever_arm) {
  const Eigen::Vector2d p_imu = projection.ToMap2d(r.lat_deg, r.lon_deg);
  Pose2d pose{p_imu.x(), p_imu.y(), r.yaw_rad};
  if (with_lever_arm) {
    const double c = std::cos(r.yaw_rad), s = std::sin(r.yaw_rad);
    pose.x_m += c * kVeloAheadOfImuM - s * kVeloLeftOfImuM;
    pose.y_m += s * kVeloAheadOfImuM + c * kVeloLeftOfImuM;
  }
  return pose;
}

Eigen::Vector2d ToMap(const Pose2d& T_map_base, const Eigen::Vector2d& p_base) {
  const double c = std::cos(T_map_base.yaw_rad), s = std::sin(T_map_base.yaw_rad);
  return {T_map_base.x_m + c * p_base.x() - s * p_base.y(),
          T_map_base.y_m + s * p_base.x() + c * p_base.y()};
}

// Shift direction k (0..7): k · 45° in the map frame (0 = east, counter-clockwise).
double ShiftDirectionRad(size_t k) { return static_cast<double>(k) * kPi / 4.0; }

// Whether shift direction k lies within 45° of the heading (a shift forward along the road).
bool AlongHeading(size_t k, double yaw_rad) {
  return std::cos(ShiftDirectionRad(k) - yaw_rad) > std::cos(kPi / 4.0);
}

struct FrameResult {
  Pose2d gps;
  double gps_ll = 0.0;
  std::array<double, 8> shift_margin{};  // directions ShiftDirectionRad(k)
  std::array<double, 2> rot_margin{};    // +20°, −20°
  size_t road_cells = 0, nonroad_cells = 0;
  double gps_dist_to_road_m = 0.0;
  // Best pose of a search around the GPS pose (±10 m in 0.5 m, ±24° in 2°), printed only.
  double best_dx_m = 0.0, best_dy_m = 0.0, best_dyaw_deg = 0.0, best_gain = 0.0;
};

FrameResult ScoreFrame(const RoadSensorModel& model, const DistanceField& field,
                       const PreparedScan& scan, const Pose2d& gps) {
  FrameResult r;
  r.gps = gps;
  r.road_cells = scan.road_u.size();
  r.nonroad_cells = scan.nonroad_u.size();
  r.gps_dist_to_road_m = field.NearestM({gps.x_m, gps.y_m});
  r.gps_ll = model.LogLikelihood(gps, scan);
  for (size_t k = 0; k < r.shift_margin.size(); ++k) {
    const double a = ShiftDirectionRad(k);
    const Pose2d p{gps.x_m + kShiftM * std::cos(a), gps.y_m + kShiftM * std::sin(a), gps.yaw_rad};
    r.shift_margin[k] = r.gps_ll - model.LogLikelihood(p, scan);
  }
  r.rot_margin[0] =
      r.gps_ll - model.LogLikelihood({gps.x_m, gps.y_m, gps.yaw_rad + kRotationRad}, scan);
  r.rot_margin[1] =
      r.gps_ll - model.LogLikelihood({gps.x_m, gps.y_m, gps.yaw_rad - kRotationRad}, scan);
  double best = r.gps_ll;
  for (int ix = -20; ix <= 20; ++ix) {
    for (int iy = -20; iy <= 20; ++iy) {
      for (int ia = -12; ia <= 12; ++ia) {
        const double ll = model.LogLikelihood(
            {gps.x_m + 0.5 * ix, gps.y_m + 0.5 * iy, gps.yaw_rad + 2.0 * ia * kPi / 180.0}, scan);
        if (ll > best) {
          best = ll;
          r.best_dx_m = 0.5 * ix;
          r.best_dy_m = 0.5 * iy;
          r.best_dyaw_deg = 2.0 * ia;
        }
      }
    }
  }
  r.best_gain = best - r.gps_ll;
  return r;
}

void Print(const char* title, const std::vector<FrameResult>& results) {
  std::printf("%s\n", title);
  std::printf(
      "frame road/nonroad d_road_m   logL(GPS) | margin, shift 5 m towards 0,45,..,315 deg (min)   "
      "     |"
      " rot +20  -20 | best in ±10 m ±24deg: dx,dy,dyaw gain\n");
  for (size_t i = 0; i < results.size(); ++i) {
    const FrameResult& r = results[i];
    std::printf("%5zu %4zu/%-4zu %8.2f %11.2f |", i, r.road_cells, r.nonroad_cells,
                r.gps_dist_to_road_m, r.gps_ll);
    for (double m : r.shift_margin) std::printf(" %6.2f", m);
    std::printf(" (%6.2f) | %6.2f %6.2f | %+5.1f,%+5.1f,%+3.0f %6.2f\n",
                *std::min_element(r.shift_margin.begin(), r.shift_margin.end()), r.rot_margin[0],
                r.rot_margin[1], r.best_dx_m, r.best_dy_m, r.best_dyaw_deg, r.best_gain);
  }
  std::fflush(stdout);
}

class OsmRealScanTest : public ::testing::Test {
 protected:
  void SetUp() override {
    auto oxts = readers::ReadKittiOxtsDir(
        testdata::DataPath("gps/kitti_raw_oxts/2011_10_03_drive_0027_oxts"));
    ASSERT_TRUE(oxts.ok()) << oxts.status().ToString();
    ASSERT_GE(oxts->size(), static_cast<size_t>(kFrames));
    oxts_.assign(oxts->begin(), oxts->begin() + kFrames);
    const readers::OxtsRecord& o = oxts_.front();
    auto projection = GeoProjection::Create({o.lat_deg, o.lon_deg, o.alt_m});
    ASSERT_TRUE(projection.ok()) << projection.status().ToString();
    projection_ = *projection;
    auto net = LoadOsmRoadNetwork(testdata::DataPath("osm/OSM_2011_09_30_drive_0028_small.xml"),
                                  *projection_);
    ASSERT_TRUE(net.ok()) << net.status().ToString();
    // The raster around the six fixes only: the cells of a scan lie within ~40 m (+5 m shift,
    // +10 m search) of them, and roads farther than 100 m cannot change a distance clamped at
    // d = 10 m.
    DistanceFieldOptions fo;  // vehicle layer, 0.5 m
    for (const readers::OxtsRecord& r : oxts_)
      fo.bounds_map.extend(projection_->ToMap2d(r.lat_deg, r.lon_deg));
    fo.margin_m = 100.0;
    auto field = DistanceField::Build(net->graph, fo);
    ASSERT_TRUE(field.ok()) << field.status().ToString();
    field_ = std::move(*field);
    auto model = RoadClassifier::Load(kModel);
    ASSERT_TRUE(model.ok()) << model.status().ToString();
    for (int i = 0; i < kFrames; ++i) {
      char name[64];
      std::snprintf(name, sizeof(name), "kitti00-semantic-mini/velodyne/%06d.bin", i);
      auto scan = readers::ReadKittiVelodyneBin(testdata::DataPath(name));
      ASSERT_TRUE(scan.ok()) << scan.status().ToString();
      auto grid = model->Classify(scan->points_sensor, KittiTBaseVelodyne(),
                                  oxts_[static_cast<size_t>(i)].timestamp_s);
      ASSERT_TRUE(grid.ok()) << grid.status().ToString();
      grids_.push_back(std::move(*grid));
    }
  }

  // Scores every frame; only cells with center_base.x() >= min_x_base_m take part.
  std::vector<FrameResult> ScoreAll(bool with_lever_arm, double min_x_base_m) const {
    SensorModelParams params;  // d = 10 m, σ1, σ2 as in the particle filter
    params.max_cells = 0;      // every cell: deterministic
    const RoadSensorModel model(&field_, params);
    std::mt19937_64 rng(1);  // not drawn from with max_cells = 0
    std::vector<FrameResult> out;
    for (size_t i = 0; i < grids_.size(); ++i) {
      ClassifiedGrid grid = grids_[i];
      std::erase_if(grid.cells,
                    [&](const RoadCell& c) { return c.center_base.x() < min_x_base_m; });
      const PreparedScan scan = model.Prepare(grid, &rng);
      out.push_back(
          ScoreFrame(model, field_, scan, GpsBasePose(*projection_, oxts_[i], with_lever_arm)));
    }
    return out;
  }

  std::vector<readers::OxtsRecord> oxts_;
  std::optional<GeoProjection> projection_;
  DistanceField field_;
  std::vector<ClassifiedGrid> grids_;
};

void ExpectRealClassifiedScan(const FrameResult& r, size_t frame, size_t min_cells_per_class) {
  EXPECT_GE(r.road_cells, min_cells_per_class) << "frame " << frame;
  EXPECT_GE(r.nonroad_cells, min_cells_per_class) << "frame " << frame;
  // The data README: frames 0-5 lie about 1 m from a road of the extract (measured 1.1-1.6 m
  // for the base under the Velodyne).
  EXPECT_LT(r.gps_dist_to_road_m, 2.5) << "frame " << frame;
}

TEST_F(OsmRealScanTest, CellsAheadOfTheCarScoreTheGpsPoseAboveEveryShiftAndRotation) {
  const std::vector<FrameResult> results = ScoreAll(/*with_lever_arm=*/true, /*min_x_base_m=*/0.0);
  Print(
      "Cells ahead of the car (x_base >= 0), base = IMU fix + lever arm (0.81 m ahead, 0.32 m "
      "right) [asserted]:",
      results);
  Print("Same without the lever arm (IMU fix as the base), diagnostic:", ScoreAll(false, 0.0));
  for (size_t i = 0; i < results.size(); ++i) {
    const FrameResult& r = results[i];
    ExpectRealClassifiedScan(r, i, 200);
    for (size_t k = 0; k < r.shift_margin.size(); ++k) {
      EXPECT_GT(r.shift_margin[k], 0.0)
          << "frame " << i << " shift 5 m towards " << 45 * k << " deg";
    }
    EXPECT_GT(r.rot_margin[0], 0.0) << "frame " << i << " rotation +20 deg";
    EXPECT_GT(r.rot_margin[1], 0.0) << "frame " << i << " rotation -20 deg";
  }
}

TEST_F(OsmRealScanTest, FullScanRanksRotationsAndShiftsNotAlongTheTruncatedRoad) {
  const std::vector<FrameResult> results = ScoreAll(/*with_lever_arm=*/true, /*min_x_base_m=*/-1e9);
  Print(
      "Full scan, base = IMU fix + lever arm [asserted: rotations, shifts more than 45 deg off the "
      "heading]:",
      results);
  for (size_t i = 0; i < results.size(); ++i) {
    const FrameResult& r = results[i];
    ExpectRealClassifiedScan(r, i, 500);
    for (size_t k = 0; k < r.shift_margin.size(); ++k) {
      if (AlongHeading(k, r.gps.yaw_rad)) continue;  // see the file comment; printed above
      EXPECT_GT(r.shift_margin[k], 0.0)
          << "frame " << i << " shift 5 m towards " << 45 * k << " deg";
    }
    EXPECT_GT(r.rot_margin[0], 0.0) << "frame " << i << " rotation +20 deg";
    EXPECT_GT(r.rot_margin[1], 0.0) << "frame " << i << " rotation -20 deg";

    // The explanation, checked: the map has no road behind the car, where the scan sees one.
    const ClassifiedGrid& grid = grids_[i];
    size_t road_behind = 0, road_behind_unmapped = 0;
    for (const RoadCell& c : grid.cells) {
      if (!c.is_road() || c.center_base.x() >= 0.0) continue;
      ++road_behind;
      road_behind_unmapped += field_.NearestM(ToMap(r.gps, c.center_base)) > 5.0f ? 1 : 0;
    }
    std::printf(
        "frame %zu: road cells behind the car %zu, of them > 5 m from every mapped road %zu\n", i,
        road_behind, road_behind_unmapped);
    // Measured: 333-391 of 401-427 road cells behind the car.
    EXPECT_GT(road_behind, 300u) << "frame " << i;
    EXPECT_GT(road_behind_unmapped, road_behind * 3 / 4) << "frame " << i;
  }
}

}  // namespace
}  // namespace mapserver::localization
