// Labels from the map (training/map_labels): a synthetic scene (labelled synthetic) seen by a
// fixed sensor for 24 scans: a wall 10 m ahead, a patch that stands in front of it for scans
// 0..11 and then leaves (parked, then gone), and a patch that crosses in front of it, one place
// per scan (moving). The rules must find each, and label files must round-trip.
#include "training/map_labels/map_labels.h"

#include <gtest/gtest.h>

#include <filesystem>
#include <fstream>

namespace mapserver::training {
namespace {

constexpr int kScans = 24;
constexpr int kParkedUntil = 11;  // last scan with the parked patch

enum class Part : uint8_t { kWall, kParked, kMover };

// Points of a vertical square patch at distance x [m], centred at (y, z), side `side` [m].
void AddPatch(double x, double y, double z, double side, double step, Part part, readers::LabelledScan& s,
              std::vector<Part>& parts) {
  for (double dy = -side / 2; dy <= side / 2 + 1e-9; dy += step) {
    for (double dz = -side / 2; dz <= side / 2 + 1e-9; dz += step) {
      s.points_sensor.push_back({static_cast<float>(x), static_cast<float>(y + dy), static_cast<float>(z + dz), 0.5f});
      parts.push_back(part);
    }
  }
}

struct SyntheticDrive {
  std::vector<readers::LabelledScan> scans;
  std::vector<std::vector<Part>> parts;
};

SyntheticDrive MakeSyntheticDrive() {
  SyntheticDrive d;
  for (int k = 0; k < kScans; ++k) {
    readers::LabelledScan s;
    s.index = k;
    s.frame = k;
    s.dataset = "synthetic-map-labels";
    std::vector<Part> parts;
    // The wall minus what the patches hide (rays stop at the patches).
    for (double y = -3.0; y <= 3.0 + 1e-9; y += 0.05) {
      for (double z = -1.0; z <= 1.0 + 1e-9; z += 0.05) {
        const bool behind_parked = k <= kParkedUntil && std::abs(y / 2 - 1.0) < 0.35 && std::abs(z / 2) < 0.35;
        const double mover_y = -2.4 + 0.2 * k;
        const bool behind_mover = std::abs(y / 2 - mover_y) < 0.25 && std::abs(z / 2) < 0.25;
        if (behind_parked || behind_mover) continue;
        s.points_sensor.push_back({10.f, static_cast<float>(y), static_cast<float>(z), 0.5f});
        parts.push_back(Part::kWall);
      }
    }
    if (k <= kParkedUntil) AddPatch(5.0, 1.0, 0.0, 0.6, 0.02, Part::kParked, s, parts);
    AddPatch(5.0, -2.4 + 0.2 * k, 0.0, 0.4, 0.02, Part::kMover, s, parts);
    s.truth.assign(s.points_sensor.size(), DynamicType::kStatic);
    s.labelled.assign(s.points_sensor.size(), 1);
    for (size_t i = 0; i < parts.size(); ++i) {
      if (parts[i] == Part::kParked) s.truth[i] = DynamicType::kMovable;
      if (parts[i] == Part::kMover) s.truth[i] = DynamicType::kMoving;
    }
    d.scans.push_back(std::move(s));
    d.parts.push_back(std::move(parts));
  }
  return d;
}

TEST(MapLabelsTest, WallIsStaticTheParkedPatchMovableTheCrossingPatchMoving) {
  const SyntheticDrive d = MakeSyntheticDrive();
  MapLabelOptions options;
  options.label_movable = true;
  auto labels = DeriveMapLabels(d.scans, mapping::MapConfig{}, options);
  ASSERT_TRUE(labels.ok()) << labels.status().ToString();
  // Per part, how its points were labelled (index = label byte).
  std::array<std::array<size_t, 4>, 3> got{};
  for (size_t k = 0; k < d.scans.size(); ++k) {
    ASSERT_EQ((*labels)[k].size(), d.scans[k].points_sensor.size());
    for (size_t i = 0; i < d.parts[k].size(); ++i) ++got[static_cast<size_t>(d.parts[k][i])][(*labels)[k][i]];
  }
  const auto share = [&](Part p, DynamicType t) {
    const auto& g = got[static_cast<size_t>(p)];
    return static_cast<double>(g[MapLabelOf(t)]) / static_cast<double>(g[0] + g[1] + g[2] + g[3]);
  };
  EXPECT_GT(share(Part::kWall, DynamicType::kStatic), 0.8);
  EXPECT_EQ(got[static_cast<size_t>(Part::kWall)][MapLabelOf(DynamicType::kMoving)], 0u);
  EXPECT_GT(share(Part::kParked, DynamicType::kMovable), 0.45);  // 0.49 measured; the rest ignored
  EXPECT_EQ(got[static_cast<size_t>(Part::kParked)][MapLabelOf(DynamicType::kStatic)], 0u);
  EXPECT_GT(share(Part::kMover, DynamicType::kMoving), 0.3);  // 0.36 measured; none mislabelled
  EXPECT_EQ(got[static_cast<size_t>(Part::kMover)][MapLabelOf(DynamicType::kStatic)], 0u);

  const MapLabelQuality q = CompareWithTruth(d.scans, *labels);
  EXPECT_GT(q.Precision(DynamicType::kStatic), 0.99);
  EXPECT_GT(q.Precision(DynamicType::kMoving), 0.99);
  EXPECT_GT(q.Recall(DynamicType::kMoving), 0.3);
}

TEST(MapLabelsTest, LabelFilesRoundTripAndAWrongSizeIsRefusedByName) {
  SyntheticDrive d = MakeSyntheticDrive();
  d.scans.resize(2);
  std::vector<std::vector<uint8_t>> labels(2);
  for (size_t k = 0; k < 2; ++k) {
    for (size_t i = 0; i < d.scans[k].points_sensor.size(); ++i) labels[k].push_back(static_cast<uint8_t>((i + k) % 4));
  }
  const auto dir = std::filesystem::temp_directory_path() / ("map_labels_test_" + std::to_string(::getpid()));
  std::filesystem::remove_all(dir);
  ASSERT_TRUE(WriteMapLabels(dir.string(), d.scans, labels).ok());
  std::vector<readers::LabelledScan> read = d.scans;
  ASSERT_TRUE(ApplyMapLabels(dir.string(), read).ok());
  for (size_t k = 0; k < 2; ++k) {
    for (size_t i = 0; i < labels[k].size(); ++i) {
      ASSERT_EQ(read[k].labelled[i], labels[k][i] != 0 ? 1 : 0);
      if (labels[k][i] != 0) {
        ASSERT_EQ(read[k].truth[i], static_cast<DynamicType>(labels[k][i] - 1));
      }
    }
  }
  read[1].points_sensor.pop_back();
  const Status wrong = ApplyMapLabels(dir.string(), read);
  EXPECT_EQ(wrong.code(), StatusCode::kInvalidArgument);
  EXPECT_NE(wrong.message().find("000001.label"), std::string::npos) << wrong.message();
  EXPECT_EQ(ApplyMapLabels((dir / "missing").string(), read).code(), StatusCode::kNotFound);
  std::filesystem::remove_all(dir);
}

}  // namespace
}  // namespace mapserver::training
