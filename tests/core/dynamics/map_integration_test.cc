// The mapping engine fed by the default dynamics estimator on the real kitti-tracking-0000 scans
// (thesis ch. 7: dynamics probabilities -> multi-class map): cells on the labelled parked cars
// come out movable; cells the moving van and cyclist passed through do not stay occupied.
#include <gtest/gtest.h>

#include <map>
#include <tuple>

#include "readers/labelled_scans.h"
#include "server/core/dynamics/estimators.h"
#include "server/core/mapping/multi_class_map.h"
#include "tests/testdata/testdata.h"

namespace mapserver {
namespace {

struct CellLabels {
  std::array<int, kNumDynamicTypes> hits{};  // labelled hits by true type, over all scans
  int last_hit_scan = -1;
};

struct CellKeyLess {
  bool operator()(const mapping::CellIndex& a, const mapping::CellIndex& b) const {
    return std::tie(a.x, a.y, a.z) < std::tie(b.x, b.y, b.z);
  }
};

TEST(MapIntegrationTest, DefaultEstimatorMakesParkedCarsMovableAndClearsWhereTheMovingPassed) {
  readers::KittiLoadOptions o;
  o.remove_ground = false;  // rays to the road clear the space above it, as a real robot's would
  auto scans = readers::LoadKittiTracking(testdata::DataPath("kitti-tracking-0000"), o);
  ASSERT_TRUE(scans.ok()) << scans.status().message();
  ASSERT_EQ(scans->size(), 100u);

  dynamics::DynamicsConfig dyn_config;  // the default estimator and models
  if (const char* e = std::getenv("MAPSERVER_TEST_ESTIMATOR")) dyn_config.estimator = e;
  auto estimator = dynamics::MakeDynamicsEstimator(dyn_config);
  ASSERT_TRUE(estimator.ok()) << estimator.status().message();
  mapping::MapConfig map_config;  // defaults: 0.2 m, multi-class, probabilistic breaks
  auto map = mapping::MultiClassMap::Create(map_config);
  ASSERT_TRUE(map.ok());

  std::map<mapping::CellIndex, CellLabels, CellKeyLess> cells;
  for (size_t k = 0; k < scans->size(); ++k) {
    const readers::LabelledScan& s = (*scans)[k];
    auto probs = (*estimator)->Estimate({s.points_sensor, s.T_map_sensor, true, s.timestamp_s});
    ASSERT_TRUE(probs.ok()) << probs.status().message();
    mapping::ScanInput in;
    in.points_sensor = s.points_sensor;
    in.probabilities = *probs;
    in.T_map_sensor = s.T_map_sensor;
    (*map)->Integrate(in, 2);
    for (size_t i = 0; i < s.points_sensor.size(); ++i) {
      if (!s.labelled[i]) continue;
      const PointXYZI& p = s.points_sensor[i];
      const Eigen::Vector3d p_map = s.T_map_sensor * Eigen::Vector3d(p.x, p.y, p.z);
      CellLabels& c = cells[(*map)->CellOfPoint(p_map)];
      ++c.hits[static_cast<size_t>(s.truth[i])];
      c.last_hit_scan = static_cast<int>(k);
    }
  }

  // Parked cars: cells hit (mostly) by labelled movable points.
  size_t parked = 0, parked_occupied = 0, parked_movable = 0;
  // Moving objects: cells hit only by labelled moving points, the last time well before the end.
  size_t swept = 0, swept_occupied = 0;
  for (const auto& [cell, c] : cells) {
    const int total = c.hits[0] + c.hits[1] + c.hits[2];
    const std::optional<mapping::CellEstimate> e = (*map)->ReadCell(cell);
    ASSERT_TRUE(e.has_value());
    if (c.hits[1] >= 3 && c.hits[1] >= 0.8 * total) {
      ++parked;
      if (e->reflectance >= 0.5f) {
        ++parked_occupied;
        parked_movable += e->most_likely == DynamicType::kMovable;
      }
    }
    if (c.hits[2] > 0 && c.hits[2] == total && c.last_hit_scan <= 85) {
      ++swept;
      swept_occupied += e->reflectance >= 0.5f;
    }
  }
  const double movable_share = static_cast<double>(parked_movable) / static_cast<double>(parked_occupied);
  const double stays_occupied = static_cast<double>(swept_occupied) / static_cast<double>(swept);
  std::printf("estimator %s: parked-car cells %zu (occupied %zu), most likely movable %.3f; cells the moving "
              "objects passed %zu, still occupied %.3f\n",
              (*estimator)->Name().c_str(), parked, parked_occupied, movable_share, swept, stays_occupied);
  RecordProperty("parked_movable_share", std::to_string(movable_share));
  RecordProperty("swept_still_occupied", std::to_string(stays_occupied));
  ASSERT_GT(parked_occupied, 200u);
  ASSERT_GT(swept, 200u);
  EXPECT_GT(movable_share, 0.7);
  EXPECT_LT(stays_occupied, 0.15);
}

}  // namespace
}  // namespace mapserver
