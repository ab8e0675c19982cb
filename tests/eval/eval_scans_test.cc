// Scans of fewer beams derived from HDL-64 scans (issue 19): which points a ring subset keeps.
#include "tests/eval/eval_scans.h"

#include <gtest/gtest.h>

#include <cmath>

namespace mapserver::eval {
namespace {

// A synthetic scan: one point at the centre of each row of the 64-row HDL-64 image, 10 m ahead,
// the row number as intensity and truth alternating by row.
LabelledScan SyntheticColumn(const dynamics::RangeImageConfig& c) {
  LabelledScan s;
  const double up = c.fov_up_deg * M_PI / 180.0, fov = (c.fov_up_deg - c.fov_down_deg) * M_PI / 180.0;
  for (int row = 0; row < c.height; ++row) {
    const double elevation = up - (row + 0.5) / c.height * fov;
    s.points_sensor.push_back({static_cast<float>(10.0 * std::cos(elevation)), 0.f,
                               static_cast<float>(10.0 * std::sin(elevation)), static_cast<float>(row)});
    s.truth.push_back(row % 3 == 0 ? DynamicType::kMoving : DynamicType::kStatic);
    s.labelled.push_back(row % 5 == 0 ? 0 : 1);
  }
  s.points_sensor.push_back({0.f, 0.f, 0.f, -1.f});  // at the origin: does not project
  s.truth.push_back(DynamicType::kStatic);
  s.labelled.push_back(1);
  return s;
}

TEST(EvalScansTest, KeepEveryNthRingKeepsThoseRingsWithTheirLabels) {
  const dynamics::RangeImageConfig hdl64;
  const LabelledScan full = SyntheticColumn(hdl64);
  for (const int keep_every : {1, 2, 4}) {
    const LabelledScan d = KeepEveryNthRing(full, keep_every, hdl64);
    ASSERT_EQ(d.points_sensor.size(), static_cast<size_t>(hdl64.height / keep_every)) << keep_every;
    ASSERT_EQ(d.truth.size(), d.points_sensor.size());
    ASSERT_EQ(d.labelled.size(), d.points_sensor.size());
    EXPECT_TRUE(d.probabilities.empty());
    for (size_t i = 0; i < d.points_sensor.size(); ++i) {
      const int row = static_cast<int>(d.points_sensor[i].intensity);
      EXPECT_EQ(row, static_cast<int>(i) * keep_every);
      EXPECT_EQ(d.truth[i], full.truth[static_cast<size_t>(row)]);
      EXPECT_EQ(d.labelled[i], full.labelled[static_cast<size_t>(row)]);
    }
  }
}

}  // namespace
}  // namespace mapserver::eval
