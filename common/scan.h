// One LiDAR sweep in the frame of the sensor that took it.
// Thread-safety: plain value type.
#pragma once

#include <cstdint>
#include <string>
#include <vector>

namespace mapserver {

// One return: position in the sensor frame [m] and intensity (sensor units, KITTI: 0..1).
// The layout (four packed float32) is also the wire layout of ingest frames.
struct PointXYZI {
  float x = 0.f;
  float y = 0.f;
  float z = 0.f;
  float intensity = 0.f;
};
static_assert(sizeof(PointXYZI) == 16, "PointXYZI must stay four packed floats");

struct Scan {
  std::vector<PointXYZI> points_sensor;
  // Laser ring (beam) index per point; empty when the source does not say.
  std::vector<uint16_t> ring;
  // Acquisition time of the sweep, seconds since the Unix epoch (or since the start of the
  // sequence where the source has no absolute time).
  double timestamp_s = 0.0;
  std::string sensor_id;

  size_t size() const { return points_sensor.size(); }
  bool has_ring() const { return !ring.empty() && ring.size() == points_sensor.size(); }
};

}  // namespace mapserver
