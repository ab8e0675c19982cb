#include "server/core/mapping/baselines.h"

#include <gtest/gtest.h>

#include <cmath>
#include <map>
#include <random>
#include <tuple>

namespace mapserver::mapping {
namespace {

MapConfig SmallConfig() {
  MapConfig c;
  c.voxel_size_m = 0.25;
  c.max_range_m = 15.0;
  c.min_range_m = 0.1;
  return c;
}

// One synthetic scan: points on the walls of a 12 m x 8 m room and a box that moves with `i`,
// with per-point probabilities that vary with the scan, seen from a pose that moves with `i`.
struct TestScan {
  std::vector<PointXYZI> points;
  std::vector<DynamicProbabilities> probs;
  Transform3d T_map_sensor = Transform3d::Identity();
};

TestScan MakeScan(int i) {
  TestScan s;
  std::mt19937 rng(static_cast<unsigned>(100 + i));
  std::uniform_real_distribution<double> u(0.0, 1.0);
  const Eigen::Vector3d sensor(1.0 + 0.3 * i, 0.5 - 0.1 * i, 1.0);
  s.T_map_sensor.translation() = sensor;
  s.T_map_sensor.linear() = Eigen::AngleAxisd(0.05 * i, Eigen::Vector3d::UnitZ()).toRotationMatrix();
  const Transform3d T_sensor_map = s.T_map_sensor.inverse();
  for (int n = 0; n < 3000; ++n) {
    Eigen::Vector3d p_map;
    const double a = u(rng), b = u(rng);
    DynamicType type = DynamicType::kStatic;
    switch (n % 5) {
      case 0: p_map = {-4.0, -4.0 + 8.0 * a, 3.0 * b}; break;
      case 1: p_map = {8.0, -4.0 + 8.0 * a, 3.0 * b}; break;
      case 2: p_map = {-4.0 + 12.0 * a, 4.0, 3.0 * b}; break;
      case 3: p_map = {-4.0 + 12.0 * a, -4.0, 3.0 * b}; break;
      default:  // a box face that moves by 0.4 m per scan
        p_map = {3.0 + 0.4 * i, -1.0 + 2.0 * a, 1.5 * b};
        type = i % 2 == 0 ? DynamicType::kMovable : DynamicType::kMoving;
        break;
    }
    const Eigen::Vector3d p = T_sensor_map * p_map;
    s.points.push_back({static_cast<float>(p.x()), static_cast<float>(p.y()),
                        static_cast<float>(p.z()), 0.f});
    const float w = static_cast<float>(0.5 + 0.5 * u(rng));
    s.probs.push_back(DynamicProbabilities::Normalized(
        type == DynamicType::kStatic ? w : 1.f - w, type == DynamicType::kMovable ? w : 0.1f,
        type == DynamicType::kMoving ? w : 0.1f));
  }
  return s;
}

ScanInput InputOf(const TestScan& s) {
  ScanInput in;
  in.points_sensor = s.points;
  in.probabilities = s.probs;
  in.T_map_sensor = s.T_map_sensor;
  return in;
}

using CellKey = std::tuple<int32_t, int32_t, int32_t>;

std::map<CellKey, CellEstimate> AllCells(const MultiClassMap& map) {
  std::map<CellKey, CellEstimate> out;
  EXPECT_TRUE(map.ForEachBlock([&](const Block& b) {
    b.ForEachCell(map.config(), [&](uint32_t local, const CellEstimate& e) {
      const CellIndex c = CellOfLocal(b.coord(), local);
      out[{c.x, c.y, c.z}] = e;
    });
  }).ok());
  return out;
}

// Number of cells that differ (missing on one side, or any estimate field different).
size_t DifferingCells(const MultiClassMap& a, const MultiClassMap& b) {
  const auto ca = AllCells(a), cb = AllCells(b);
  size_t diff = 0;
  for (const auto& [key, ea] : ca) {
    auto it = cb.find(key);
    if (it == cb.end()) {
      ++diff;
      continue;
    }
    const CellEstimate& eb = it->second;
    const bool same = ea.reflectance == eb.reflectance &&
                      ea.reflectance_reflection == eb.reflectance_reflection &&
                      ea.reflectance_decay == eb.reflectance_decay &&
                      ea.reflectance_histogram == eb.reflectance_histogram &&
                      ea.reflectance_static == eb.reflectance_static &&
                      ea.histogram == eb.histogram && ea.most_likely == eb.most_likely &&
                      ea.hits == eb.hits && ea.misses == eb.misses &&
                      ea.last_break_scan == eb.last_break_scan;
    diff += same ? 0 : 1;
  }
  for (const auto& [key, eb] : cb) diff += ca.count(key) ? 0 : 1;
  return diff;
}

std::unique_ptr<MultiClassMap> FreshAllDataMap(const std::vector<TestScan>& scans, size_t from) {
  MapConfig c = SmallConfig();
  c.breaks.method = BreakMethod::kNone;
  auto map = std::move(*MultiClassMap::Create(c));
  for (size_t i = from; i < scans.size(); ++i) map->Integrate(InputOf(scans[i]));
  return map;
}

TEST(LastScansMapTest, RejectsZeroScansAndBadConfig) {
  EXPECT_EQ(LastScansMap::Create(SmallConfig(), 0).status().code(), StatusCode::kInvalidArgument);
  MapConfig bad = SmallConfig();
  bad.voxel_size_m = 0.0;
  EXPECT_EQ(LastScansMap::Create(bad, 1).status().code(), StatusCode::kInvalidArgument);
}

TEST(LastScansMapTest, UsesAllDataOfItsScans) {
  MapConfig c = SmallConfig();
  c.breaks = {BreakMethod::kProbabilistic, 0.3f};
  auto last = std::move(*LastScansMap::Create(c, 3));
  EXPECT_EQ(last->config().breaks.method, BreakMethod::kNone);
  EXPECT_EQ(last->config().voxel_size_m, c.voxel_size_m);
  EXPECT_EQ(last->map().scan_count(), 0u);
}

TEST(LastScansMapTest, EqualsFreshMapsOfTheLastScans) {
  std::vector<TestScan> scans;
  for (int i = 0; i < 5; ++i) scans.push_back(MakeScan(i));
  auto last1 = std::move(*LastScansMap::Create(SmallConfig(), 1));
  auto last3 = std::move(*LastScansMap::Create(SmallConfig(), 3));
  for (const TestScan& s : scans) {
    last1->Integrate(InputOf(s));
    last3->Integrate(InputOf(s));
  }
  EXPECT_EQ(last1->scans_kept(), 1u);
  EXPECT_EQ(last3->scans_kept(), 3u);
  EXPECT_EQ(last1->map().scan_count(), 1u);
  EXPECT_EQ(last3->map().scan_count(), 3u);

  const auto only_last = FreshAllDataMap(scans, 4);
  const auto last_three = FreshAllDataMap(scans, 2);
  const auto all = FreshAllDataMap(scans, 0);
  ASSERT_GT(AllCells(*only_last).size(), 1000u);
  EXPECT_EQ(DifferingCells(last1->map(), *only_last), 0u);
  EXPECT_EQ(DifferingCells(last3->map(), *last_three), 0u);
  // The comparison can tell the maps apart: other scan sets give other maps.
  EXPECT_GT(DifferingCells(last3->map(), *only_last), 100u);
  EXPECT_GT(DifferingCells(last3->map(), *all), 100u);
}

TEST(LastScansMapTest, FewerScansThanKKeepsThemAll) {
  std::vector<TestScan> scans{MakeScan(0), MakeScan(1)};
  auto last3 = std::move(*LastScansMap::Create(SmallConfig(), 3));
  for (const TestScan& s : scans) last3->Integrate(InputOf(s));
  EXPECT_EQ(last3->scans_kept(), 2u);
  EXPECT_EQ(DifferingCells(last3->map(), *FreshAllDataMap(scans, 0)), 0u);
}

}  // namespace
}  // namespace mapserver::mapping
