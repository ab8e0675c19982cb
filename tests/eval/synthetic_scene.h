// A SYNTHETIC street scene with changes at known scans, and a small ray caster that scans it
// like a 64-beam LiDAR. Used by `mapeval actuality --scene synthetic` to measure how quickly the
// break point methods follow known changes; nothing here is real data.
//
// The scene (map frame: x along the street, y to the left, z up [m]; scans numbered 1..N like
// the map's scan index):
//  - a ground plane at z = kGroundZ, two building facades along the street (y in [7.1, 8.1] and
//    [-8.1, -7.1], x in [-40.1, 140.1], 12 m high); every flat face lies mid-cell at 0.2 m;
//  - car A arrives: absent before scan 10, drives towards its parking place (centre x 24.1,
//    y 4.6) at 3 m per scan during scans 10..19 (moving), parked from kCarParksScan = 20 (movable);
//  - car B leaves: parked (centre x 18.1, y -4.6) until scan 39 (movable), drives away at 5 m per
//    scan from kCarLeavesScan = 40 on (moving), so its parking place is empty from scan 40;
//  - two pedestrians stand on opposite sidewalks (movable), cross the street during scans
//    30..45 (moving) and stand again afterwards;
//  - the sensor drives along the street at 0.5 m per scan and stands still from scan 25 on.
// Per point, the ground truth type is that of the object the ray hit at that scan.
//
// Thread-safety: SyntheticStreet is immutable after construction; all methods are const.
#pragma once

#include <Eigen/Geometry>
#include <cstdint>
#include <optional>
#include <vector>

#include "common/dynamic_probabilities.h"
#include "common/pose.h"
#include "tests/eval/eval_scans.h"

namespace mapserver::eval {

enum SyntheticObject : int16_t {
  kGroundObject = 0,
  kFacadeLeftObject = 1,
  kFacadeRightObject = 2,
  kCarArrivingObject = 3,  // car A
  kCarLeavingObject = 4,   // car B
  kPedestrian1Object = 5,
  kPedestrian2Object = 6,
  kNumSyntheticObjects = 7,
};
const char* SyntheticObjectName(int object);

inline constexpr double kGroundZ = 0.1;  // a cell centre at 0.2 m cells: hits stay in one layer
inline constexpr int kCarArrivesScan = 10;
inline constexpr int kCarParksScan = 20;
inline constexpr int kCarLeavesScan = 40;
inline constexpr int kPedestriansStartScan = 30;
inline constexpr int kPedestriansEndScan = 45;
inline constexpr int kSensorStopsScan = 25;

struct SyntheticSensor {
  int beams = 64;
  double elevation_min_deg = -24.8;
  double elevation_max_deg = 2.0;
  int azimuth_steps = 1024;
  double max_range_m = 80.0;  // rays without a hit closer than this give no point
  double height_m = 1.73;     // above the ground plane
};

struct SyntheticSceneOptions {
  int num_scans = 60;
  SyntheticSensor sensor;
};

struct RayHit {
  double range_m = 0.0;
  int object = -1;
  DynamicType type = DynamicType::kStatic;
};

class SyntheticStreet {
 public:
  explicit SyntheticStreet(const SyntheticSceneOptions& options = {}) : options_(options) {}

  const SyntheticSceneOptions& options() const { return options_; }
  // Pose of the sensor at `scan` (1-based); no rotation (sensor x along the street).
  Transform3d SensorPose(int scan) const;
  // The type object `object` has at `scan`: static for ground and facades.
  DynamicType TypeOf(int object, int scan) const;
  // The box of a car at `scan` (axis-aligned), or nullopt while it is not in the scene.
  std::optional<Eigen::AlignedBox3d> CarBox(int object, int scan) const;
  // Centre of a pedestrian's cylinder base at `scan`.
  Eigen::Vector2d PedestrianXY(int object, int scan) const;

  // The first surface a ray hits at `scan`: origin and unit direction in the map frame. nullopt
  // when nothing is hit within max range.
  std::optional<RayHit> CastRay(int scan, const Eigen::Vector3d& origin_map,
                                const Eigen::Vector3d& dir_map) const;

  // One full scan (beams x azimuth steps rays from SensorPose(scan)): points in the sensor frame
  // with truth, object ids, all points labelled. index = scan - 1, frame = scan.
  LabelledScan MakeScan(int scan) const;
  // Scans 1..num_scans.
  std::vector<LabelledScan> MakeSequence() const;

 private:
  SyntheticSceneOptions options_;
};

}  // namespace mapserver::eval
