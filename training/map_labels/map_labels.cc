#include "training/map_labels/map_labels.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <optional>
#include <unordered_map>

#include "server/core/mapping/map_evidence.h"
#include "server/core/mapping/multi_class_map.h"

namespace mapserver::training {
namespace {

uint64_t CellKey(const mapping::CellIndex& c) {
  constexpr uint64_t kMask = (uint64_t{1} << 21) - 1;
  return (static_cast<uint64_t>(static_cast<uint32_t>(c.x)) & kMask) |
         ((static_cast<uint64_t>(static_cast<uint32_t>(c.y)) & kMask) << 21) |
         ((static_cast<uint64_t>(static_cast<uint32_t>(c.z)) & kMask) << 42);
}

// Consecutive scans (gaps of one scan allowed) around scan k in `hit_scans` (sorted, holds k).
int RunAround(const std::vector<uint16_t>& hit_scans, uint16_t k) {
  const auto at = std::lower_bound(hit_scans.begin(), hit_scans.end(), k);
  size_t lo = static_cast<size_t>(at - hit_scans.begin()), hi = lo;
  while (lo > 0 && hit_scans[lo] - hit_scans[lo - 1] <= 2) --lo;
  while (hi + 1 < hit_scans.size() && hit_scans[hi + 1] - hit_scans[hi] <= 2) ++hi;
  return hit_scans[hi] - hit_scans[lo] + 1;
}

std::string LabelPath(const std::string& dir, int frame) {
  char name[32];
  std::snprintf(name, sizeof name, "%06d.label", frame);
  return (std::filesystem::path(dir) / name).string();
}

double Ratio(size_t a, size_t b) { return b == 0 ? 0.0 : static_cast<double>(a) / static_cast<double>(b); }

}  // namespace

double MapLabelQuality::Precision(DynamicType t) const {
  const auto i = static_cast<size_t>(t);
  return Ratio(true_positive[i], labelled_with_truth[i]);
}

double MapLabelQuality::Recall(DynamicType t) const {
  const auto i = static_cast<size_t>(t);
  return Ratio(true_positive[i], truth[i]);
}

StatusOr<std::vector<std::vector<uint8_t>>> DeriveMapLabels(std::span<const readers::LabelledScan> scans,
                                                            const mapping::MapConfig& map_config,
                                                            const MapLabelOptions& options) {
  if (scans.size() > 0xFFFF) return InvalidArgumentError("scans: at most 65535 per drive");
  for (const readers::LabelledScan& s : scans) {
    if (!s.has_pose) return InvalidArgumentError("scans: scan " + std::to_string(s.frame) + " has no pose");
  }
  auto map = mapping::MultiClassMap::Create(map_config);
  if (!map.ok()) return map.status();
  // Every scan integrated with all points static, and the cell of each of its points.
  std::vector<std::vector<mapping::CellIndex>> cells(scans.size());
  std::unordered_map<uint64_t, std::vector<uint16_t>> hit_scans;
  for (size_t k = 0; k < scans.size(); ++k) {
    const readers::LabelledScan& s = scans[k];
    mapping::ScanInput input;
    input.points_sensor = s.points_sensor;
    input.T_map_sensor = s.T_map_sensor;
    (*map)->Integrate(input);
    cells[k].reserve(s.points_sensor.size());
    for (const PointXYZI& p : s.points_sensor) {
      const Eigen::Vector3d p_map = s.T_map_sensor * Eigen::Vector3d(p.x, p.y, p.z);
      cells[k].push_back((*map)->CellOfPoint(p_map));
      std::vector<uint16_t>& h = hit_scans[CellKey(cells[k].back())];
      if (h.empty() || h.back() != k) h.push_back(static_cast<uint16_t>(k));
    }
  }
  std::vector<std::vector<uint8_t>> labels(scans.size());
  std::vector<std::optional<mapping::CellEstimate>> estimates;
  for (size_t k = 0; k < scans.size(); ++k) {
    estimates.assign(cells[k].size(), std::nullopt);
    (*map)->ReadCells(cells[k], estimates);
    const std::vector<mapping::MapEvidence> evidence =
        mapping::ReadMapEvidence(**map, scans[k].points_sensor, scans[k].T_map_sensor, options.free_radius_cells);
    labels[k].assign(cells[k].size(), kNoMapLabel);
    const auto map_scan = static_cast<uint32_t>(k + 1);
    const auto min_free = static_cast<float>(std::log1p(options.freed_min_misses));
    for (size_t i = 0; i < cells[k].size(); ++i) {
      const std::optional<mapping::CellEstimate>& e = estimates[i];
      if (!e) continue;
      const std::vector<uint16_t>& h = hit_scans[CellKey(cells[k][i])];
      // Freed: the cell holds only misses since its last break, enough of them, and so do its
      // neighbours within free_radius_cells (0 by default: the cell alone).
      const bool freed = e->hits <= 0.f && evidence[i][mapping::kFreeSeen] >= min_free &&
                         static_cast<double>(scans[k].points_sensor[i].z) >= options.ground_z_m;
      if (freed) {
        const int run = RunAround(h, static_cast<uint16_t>(k));
        if (run <= options.moving_max_run) {
          labels[k][i] = MapLabelOf(DynamicType::kMoving);
        } else if (options.label_movable && run >= options.movable_min_run) {
          labels[k][i] = MapLabelOf(DynamicType::kMovable);
        }
      } else if (e->hits > 0.f && e->last_break_scan <= map_scan &&
                 static_cast<int>(h.size()) >= options.static_min_scans &&
                 static_cast<double>(e->misses) <= options.static_max_miss_ratio * static_cast<double>(e->hits)) {
        labels[k][i] = MapLabelOf(DynamicType::kStatic);
      }
    }
  }
  return labels;
}

MapLabelQuality CompareWithTruth(std::span<const readers::LabelledScan> scans,
                                 std::span<const std::vector<uint8_t>> labels) {
  MapLabelQuality q;
  for (size_t k = 0; k < scans.size() && k < labels.size(); ++k) {
    const readers::LabelledScan& s = scans[k];
    for (size_t i = 0; i < labels[k].size(); ++i) {
      ++q.points;
      const uint8_t l = labels[k][i];
      const bool has_truth = i < s.labelled.size() && s.labelled[i] != 0 && i < s.truth.size();
      const auto truth = has_truth ? static_cast<size_t>(s.truth[i]) : 0;
      if (has_truth) ++q.truth[truth];
      if (l == kNoMapLabel) {
        ++q.ignored;
        continue;
      }
      const auto label = static_cast<size_t>(l - 1);
      ++q.labelled[label];
      if (!has_truth) continue;
      ++q.labelled_with_truth[label];
      if (label == truth) ++q.true_positive[label];
    }
  }
  return q;
}

Status WriteMapLabels(const std::string& dir, std::span<const readers::LabelledScan> scans,
                      std::span<const std::vector<uint8_t>> labels) {
  std::error_code ec;
  std::filesystem::create_directories(dir, ec);
  if (ec) return InternalError("labels: cannot create " + dir + ": " + ec.message());
  for (size_t k = 0; k < scans.size() && k < labels.size(); ++k) {
    const std::string path = LabelPath(dir, scans[k].frame);
    std::ofstream f(path, std::ios::binary | std::ios::trunc);
    f.write(reinterpret_cast<const char*>(labels[k].data()), static_cast<std::streamsize>(labels[k].size()));
    if (!f) return InternalError("labels: cannot write " + path);
  }
  return Status::Ok();
}

Status ApplyMapLabels(const std::string& dir, std::vector<readers::LabelledScan>& scans) {
  if (!std::filesystem::is_directory(dir)) return NotFoundError("labels: " + dir + " is not a folder");
  for (readers::LabelledScan& s : scans) {
    const std::string path = LabelPath(dir, s.frame);
    s.truth.assign(s.points_sensor.size(), DynamicType::kStatic);
    s.labelled.assign(s.points_sensor.size(), 0);
    s.two_class = false;
    std::ifstream f(path, std::ios::binary | std::ios::ate);
    if (!f) continue;
    const auto size = static_cast<size_t>(f.tellg());
    if (size != s.points_sensor.size()) {
      return InvalidArgumentError("labels: " + path + " holds " + std::to_string(size) + " labels for a scan of " +
                                  std::to_string(s.points_sensor.size()) + " points");
    }
    std::vector<uint8_t> bytes(size);
    f.seekg(0);
    f.read(reinterpret_cast<char*>(bytes.data()), static_cast<std::streamsize>(size));
    if (!f) return InternalError("labels: cannot read " + path);
    for (size_t i = 0; i < size; ++i) {
      if (bytes[i] == kNoMapLabel) continue;
      if (bytes[i] > kNumDynamicTypes) {
        return InvalidArgumentError("labels: " + path + " holds the byte " + std::to_string(bytes[i]) +
                                    " (0 = none, 1..3 = static, movable, moving)");
      }
      s.truth[i] = static_cast<DynamicType>(bytes[i] - 1);
      s.labelled[i] = 1;
    }
  }
  return Status::Ok();
}

}  // namespace mapserver::training
