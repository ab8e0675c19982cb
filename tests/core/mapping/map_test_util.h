// Helpers shared by the mapping tests: a small map configuration and map construction.
#pragma once

#include <gtest/gtest.h>

#include <memory>

#include "server/core/mapping/multi_class_map.h"

namespace mapserver::mapping::testing {

// 10 m range, 5 cm minimum range, the given voxel size.
inline MapConfig SmallConfig(double voxel = 0.1) {
  MapConfig c;
  c.voxel_size_m = voxel;
  c.max_range_m = 10.0;
  c.min_range_m = 0.05;
  return c;
}

// A map of `c`; a failed Create is a test failure and gives nullptr.
inline std::unique_ptr<MultiClassMap> MakeMap(const MapConfig& c) {
  auto m = MultiClassMap::Create(c);
  EXPECT_TRUE(m.ok()) << m.status().ToString();
  return m.ok() ? std::move(*m) : nullptr;
}

}  // namespace mapserver::mapping::testing
