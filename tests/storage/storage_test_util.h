// Helpers of the storage tests: real KITTI frames (kitti00-semantic-mini, read in place) with
// seeded per-point dynamic probabilities, a frame wire format for the scan log, and exact
// comparison of maps.
#pragma once

#include <gtest/gtest.h>

#include <cstring>
#include <map>
#include <random>
#include <string>
#include <vector>

#include "readers/kitti_odometry.h"
#include "readers/kitti_velodyne.h"
#include "server/core/mapping/block_codec.h"
#include "server/core/mapping/multi_class_map.h"
#include "tests/testdata/testdata.h"

namespace mapserver::storage::testing {

struct TestFrame {
  std::vector<PointXYZI> points_sensor;
  std::vector<DynamicProbabilities> probabilities;
  Transform3d T_map_sensor = Transform3d::Identity();

  mapping::ScanInput Input() const {
    mapping::ScanInput in;
    in.points_sensor = points_sensor;
    in.probabilities = probabilities;
    in.T_map_sensor = T_map_sensor;
    return in;
  }
};

// 0.2 m cells, 25 m range: real scans, a few hundred blocks, fast enough for unit tests.
inline mapping::MapConfig TestConfig() {
  mapping::MapConfig c;
  c.voxel_size_m = 0.2;
  c.max_range_m = 25.0;
  c.min_range_m = 0.5;
  return c;
}

// `count` frames: KITTI seq 00 frames 0..5 over and over with their LiDAR poses, every
// `stride`-th point, each point static, movable or moving with seeded random probabilities, so
// that cells get mixed histograms and break points.
inline std::vector<TestFrame> LoadKittiFrames(size_t count, uint32_t seed, size_t stride = 2) {
  std::vector<TestFrame> frames;
  auto cam = readers::ReadKittiOdometryPoses(testdata::DataPath("kitti00-semantic-mini/poses.txt"));
  auto calib = readers::ReadKittiOdometryCalib(testdata::DataPath("kitti00-semantic-mini/calib.txt"));
  EXPECT_TRUE(cam.ok()) << cam.status().ToString();
  EXPECT_TRUE(calib.ok()) << calib.status().ToString();
  if (!cam.ok() || !calib.ok()) return frames;
  const std::vector<Transform3d> T_velo0_velo = readers::LidarPosesFromCameraPoses(*cam, calib->T_cam0_velo);
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> u(0.f, 1.f);
  for (size_t i = 0; i < count; ++i) {
    const size_t f = i % 6;
    auto scan = readers::ReadKittiVelodyneBin(
        testdata::DataPath("kitti00-semantic-mini/velodyne/00000" + std::to_string(f) + ".bin"));
    EXPECT_TRUE(scan.ok()) << scan.status().ToString();
    if (!scan.ok()) return {};
    TestFrame frame;
    frame.T_map_sensor = T_velo0_velo[f];
    for (size_t p = 0; p < scan->points_sensor.size(); p += stride) {
      frame.points_sensor.push_back(scan->points_sensor[p]);
      const float r = u(rng);
      const float a = u(rng), b = u(rng);
      frame.probabilities.push_back(r < 0.7f   ? DynamicProbabilities::Normalized(0.8f + a, 0.1f * b, 0.05f)
                                    : r < 0.85f ? DynamicProbabilities::Normalized(0.1f * a, 0.7f + b, 0.1f)
                                                : DynamicProbabilities::Normalized(0.05f, 0.1f * a, 0.7f + b));
    }
    frames.push_back(std::move(frame));
  }
  return frames;
}

// Frame wire format of these tests: u64 n, n points, n probabilities, 16 doubles of the pose.
inline std::string EncodeFrame(const TestFrame& f) {
  const uint64_t n = f.points_sensor.size();
  std::string out(8 + n * (sizeof(PointXYZI) + sizeof(DynamicProbabilities)) + 16 * sizeof(double), '\0');
  char* p = out.data();
  std::memcpy(p, &n, 8);
  std::memcpy(p + 8, f.points_sensor.data(), n * sizeof(PointXYZI));
  std::memcpy(p + 8 + n * sizeof(PointXYZI), f.probabilities.data(), n * sizeof(DynamicProbabilities));
  std::memcpy(p + 8 + n * (sizeof(PointXYZI) + sizeof(DynamicProbabilities)), f.T_map_sensor.matrix().data(),
              16 * sizeof(double));
  return out;
}

inline bool DecodeFrame(std::string_view bytes, TestFrame& f) {
  uint64_t n = 0;
  if (bytes.size() < 8) return false;
  std::memcpy(&n, bytes.data(), 8);
  if (bytes.size() != 8 + n * (sizeof(PointXYZI) + sizeof(DynamicProbabilities)) + 16 * sizeof(double)) return false;
  f.points_sensor.resize(n);
  f.probabilities.resize(n);
  const char* p = bytes.data();
  std::memcpy(f.points_sensor.data(), p + 8, n * sizeof(PointXYZI));
  std::memcpy(f.probabilities.data(), p + 8 + n * sizeof(PointXYZI), n * sizeof(DynamicProbabilities));
  std::memcpy(f.T_map_sensor.matrix().data(), p + 8 + n * (sizeof(PointXYZI) + sizeof(DynamicProbabilities)),
              16 * sizeof(double));
  return true;
}

// Every block of `map`, encoded, by packed key.
inline std::map<mapping::BlockKey, std::string> EncodedBlocks(const mapping::MultiClassMap& map) {
  std::map<mapping::BlockKey, std::string> out;
  EXPECT_TRUE(
      map.ForEachBlock([&](const mapping::Block& b) { out[mapping::PackBlockKey(b.coord())] = mapping::EncodeBlock(b); })
          .ok());
  return out;
}

// Field by field, bit-exact (floats compared with ==, NaN never expected).
inline void ExpectSameEstimate(const mapping::CellEstimate& a, const mapping::CellEstimate& b,
                               const std::string& where) {
  EXPECT_EQ(a.reflectance, b.reflectance) << where;
  EXPECT_EQ(a.reflectance_reflection, b.reflectance_reflection) << where;
  EXPECT_EQ(a.reflectance_decay, b.reflectance_decay) << where;
  EXPECT_EQ(a.reflectance_histogram, b.reflectance_histogram) << where;
  EXPECT_EQ(a.reflectance_static, b.reflectance_static) << where;
  for (size_t i = 0; i < a.histogram.size(); ++i) EXPECT_EQ(a.histogram[i], b.histogram[i]) << where << " bin " << i;
  EXPECT_EQ(a.types.p_static, b.types.p_static) << where;
  EXPECT_EQ(a.types.p_movable, b.types.p_movable) << where;
  EXPECT_EQ(a.types.p_moving, b.types.p_moving) << where;
  EXPECT_EQ(a.most_likely, b.most_likely) << where;
  EXPECT_EQ(a.last_break_scan, b.last_break_scan) << where;
  EXPECT_EQ(a.hits, b.hits) << where;
  EXPECT_EQ(a.misses, b.misses) << where;
}

// Every cell estimate of `a`'s blocks equals `b`'s; returns the number of cells compared.
inline size_t ExpectSameCells(const mapping::MultiClassMap& a, const mapping::MultiClassMap& b) {
  size_t cells = 0, mismatches = 0;
  const Status read = a.ForEachBlock([&](const mapping::Block& block) {
    block.ForEachCell(a.config(), [&](uint32_t local, const mapping::CellEstimate& e) {
      ++cells;
      const mapping::CellIndex c = mapping::CellOfLocal(block.coord(), local);
      const std::optional<mapping::CellEstimate> other = b.ReadCell(c);
      if (!other.has_value()) {
        if (++mismatches < 5) ADD_FAILURE() << "cell " << c.x << "," << c.y << "," << c.z << " missing";
        return;
      }
      if (mismatches < 5) ExpectSameEstimate(e, *other, "cell " + std::to_string(c.x) + "," + std::to_string(c.y) + "," + std::to_string(c.z));
    });
  });
  EXPECT_TRUE(read.ok()) << read.ToString();
  EXPECT_EQ(mismatches, 0u);
  EXPECT_EQ(a.Stats().known_cells, b.Stats().known_cells);
  return cells;
}

}  // namespace mapserver::storage::testing
