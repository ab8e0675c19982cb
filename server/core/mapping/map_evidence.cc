#include "server/core/mapping/map_evidence.h"

#include <algorithm>
#include <cmath>
#include <fstream>
#include <nlohmann/json.hpp>
#include <sstream>
#include <tuple>

#include "server/core/mapping/multi_class_map.h"

namespace mapserver::mapping {
namespace {

constexpr const char* kFormat = "mapserver-map-evidence-1";
constexpr std::array<const char*, 2> kWeightedClasses = {"movable", "moving"};

}  // namespace

const std::array<const char*, kNumMapEvidenceFeatures>& MapEvidenceFeatureNames() {
  static const std::array<const char*, kNumMapEvidenceFeatures> names = {
      "known", "free_seen", "rich_static", "rich_movable", "rich_moving", "rich_miss", "rich_hits"};
  return names;
}

MapEvidence EvidenceOfCell(const std::optional<CellEstimate>& cell) {
  MapEvidence f{};
  if (!cell) return f;
  f[kKnown] = 1.f;
  if (cell->hits <= 0.f) {
    f[kFreeSeen] = std::log1p(std::max(cell->misses, 0.f));
    return f;
  }
  f[kRichStatic] = cell->types.p_static;
  f[kRichMovable] = cell->types.p_movable;
  f[kRichMoving] = cell->types.p_moving;
  f[kRichMiss] = cell->histogram[kMissBin];
  f[kRichHits] = std::log1p(cell->hits);
  return f;
}

std::vector<MapEvidence> ReadMapEvidence(const MultiClassMap& map, std::span<const PointXYZI> points_sensor,
                                         const Transform3d& T_map_sensor, int free_radius_cells) {
  std::vector<MapEvidence> out(points_sensor.size(), MapEvidence{});
  // Each point's cell, then the distinct cells (a scan's points share cells).
  std::vector<std::pair<CellIndex, uint32_t>> point_cells;
  point_cells.reserve(points_sensor.size());
  // Cells beyond this many voxels from the origin would overflow the key range.
  const double limit_m = map.config().voxel_size_m * double{1 << 29};
  for (size_t i = 0; i < points_sensor.size(); ++i) {
    const PointXYZI& p = points_sensor[i];
    const Eigen::Vector3d p_map = T_map_sensor * Eigen::Vector3d(p.x, p.y, p.z);
    if (!p_map.allFinite() || p_map.cwiseAbs().maxCoeff() >= limit_m) continue;
    point_cells.emplace_back(map.CellOfPoint(p_map), static_cast<uint32_t>(i));
  }
  const auto less = [](const CellIndex& a, const CellIndex& b) {
    return std::tie(a.x, a.y, a.z) < std::tie(b.x, b.y, b.z);
  };
  std::sort(point_cells.begin(), point_cells.end(),
            [&](const auto& a, const auto& b) { return less(a.first, b.first); });
  std::vector<CellIndex> cells;
  for (const auto& [cell, point] : point_cells) {
    if (cells.empty() || less(cells.back(), cell)) cells.push_back(cell);
  }
  std::vector<std::optional<CellEstimate>> estimates(cells.size());
  map.ReadCells(cells, estimates);
  std::vector<MapEvidence> evidence(cells.size());
  for (size_t k = 0; k < cells.size(); ++k) evidence[k] = EvidenceOfCell(estimates[k]);

  const int r = std::max(free_radius_cells, 0);
  if (r > 0) {
    // The neighbours of the cells that are free themselves: the free evidence is their least.
    std::vector<CellIndex> around;
    std::vector<uint32_t> owner;
    for (size_t k = 0; k < cells.size(); ++k) {
      if (evidence[k][kFreeSeen] <= 0.f) continue;
      for (int dz = -r; dz <= r; ++dz) {
        for (int dy = -r; dy <= r; ++dy) {
          for (int dx = -r; dx <= r; ++dx) {
            if (dx == 0 && dy == 0 && dz == 0) continue;
            around.push_back({cells[k].x + dx, cells[k].y + dy, cells[k].z + dz});
            owner.push_back(static_cast<uint32_t>(k));
          }
        }
      }
    }
    std::vector<std::optional<CellEstimate>> neighbours(around.size());
    map.ReadCells(around, neighbours);
    for (size_t n = 0; n < around.size(); ++n) {
      MapEvidence& e = evidence[owner[n]];
      const std::optional<CellEstimate>& c = neighbours[n];
      const float free = (c && c->hits <= 0.f) ? std::log1p(std::max(c->misses, 0.f)) : 0.f;
      e[kFreeSeen] = std::min(e[kFreeSeen], free);
    }
  }
  size_t k = 0;
  for (const auto& [cell, point] : point_cells) {
    while (less(cells[k], cell)) ++k;
    out[point] = evidence[k];
  }
  return out;
}

DynamicProbabilities FuseMapEvidence(const MapEvidenceModel& model, const DynamicProbabilities& p,
                                     const MapEvidence& evidence) {
  if (evidence[kKnown] == 0.f) return p;
  std::array<double, kNumDynamicTypes> logit = {
      std::log(std::max(p.p_static, kMinLogProbability)), std::log(std::max(p.p_movable, kMinLogProbability)),
      std::log(std::max(p.p_moving, kMinLogProbability))};
  for (size_t k = 0; k < 2; ++k) {
    double s = 0;
    for (size_t j = 0; j < kNumMapEvidenceFeatures; ++j) s += double{model.weights[k][j]} * double{evidence[j]};
    logit[k + 1] += s;
  }
  const double top = std::max({logit[0], logit[1], logit[2]});
  std::array<double, kNumDynamicTypes> w{};
  double sum = 0;
  for (size_t k = 0; k < kNumDynamicTypes; ++k) {
    w[k] = std::exp(logit[k] - top);
    sum += w[k];
  }
  return {static_cast<float>(w[0] / sum), static_cast<float>(w[1] / sum), static_cast<float>(w[2] / sum)};
}

void FuseMapEvidence(const MapEvidenceModel& model, std::span<const MapEvidence> evidence,
                     std::span<DynamicProbabilities> probabilities) {
  for (size_t i = 0; i < probabilities.size() && i < evidence.size(); ++i) {
    probabilities[i] = FuseMapEvidence(model, probabilities[i], evidence[i]);
  }
}

StatusOr<MapEvidenceModel> ParseMapEvidenceModel(std::string_view json_text) {
  const nlohmann::json j = nlohmann::json::parse(json_text, nullptr, /*allow_exceptions=*/false);
  if (j.is_discarded() || !j.is_object()) return InvalidArgumentError("map evidence model: not a JSON object");
  if (!j.contains("format") || j["format"] != kFormat) {
    return InvalidArgumentError(std::string("map evidence model: format: expected \"") + kFormat + "\"");
  }
  if (!j.contains("weights") || !j["weights"].is_object()) {
    return InvalidArgumentError("map evidence model: weights: expected an object by class");
  }
  MapEvidenceModel m;
  if (!j.contains("free_radius_cells") || !j["free_radius_cells"].is_number_integer() ||
      j["free_radius_cells"].get<int>() < 0 || j["free_radius_cells"].get<int>() > 3) {
    return InvalidArgumentError("map evidence model: free_radius_cells: expected an integer in [0, 3]");
  }
  m.free_radius_cells = j["free_radius_cells"].get<int>();
  for (size_t k = 0; k < kWeightedClasses.size(); ++k) {
    const std::string field = std::string("weights.") + kWeightedClasses[k];
    const nlohmann::json& c = j["weights"];
    if (!c.contains(kWeightedClasses[k]) || !c[kWeightedClasses[k]].is_object()) {
      return InvalidArgumentError("map evidence model: " + field + ": expected an object by feature");
    }
    const nlohmann::json& byf = c[kWeightedClasses[k]];
    for (size_t f = 0; f < kNumMapEvidenceFeatures; ++f) {
      const char* name = MapEvidenceFeatureNames()[f];
      if (!byf.contains(name) || !byf[name].is_number()) {
        return InvalidArgumentError("map evidence model: " + field + "." + name + ": expected a number");
      }
      const double v = byf[name].get<double>();
      if (!std::isfinite(v) || std::abs(v) > 1e3) {
        return InvalidArgumentError("map evidence model: " + field + "." + name + ": expected a finite number within +-1000");
      }
      m.weights[k][f] = static_cast<float>(v);
    }
  }
  return m;
}

StatusOr<MapEvidenceModel> LoadMapEvidenceModel(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) return NotFoundError("map evidence model: cannot read " + path);
  std::ostringstream text;
  text << in.rdbuf();
  auto m = ParseMapEvidenceModel(text.str());
  if (!m.ok()) return Status(m.status().code(), path + ": " + m.status().message());
  return m;
}

std::string MapEvidenceModelJson(const MapEvidenceModel& model, std::string_view training_json) {
  nlohmann::ordered_json j;
  j["format"] = kFormat;
  j["fusion"] = "log p'(k) = log p(k) + sum_j w[k][j] f_j, then normalised; static is the reference class";
  j["features"] = MapEvidenceFeatureNames();
  j["free_radius_cells"] = model.free_radius_cells;
  for (size_t k = 0; k < kWeightedClasses.size(); ++k) {
    for (size_t f = 0; f < kNumMapEvidenceFeatures; ++f) {
      j["weights"][kWeightedClasses[k]][MapEvidenceFeatureNames()[f]] = model.weights[k][f];
    }
  }
  if (!training_json.empty()) {
    const nlohmann::ordered_json t = nlohmann::ordered_json::parse(training_json, nullptr, false);
    if (!t.is_discarded()) j["training"] = t;
  }
  return j.dump(1) + "\n";
}

}  // namespace mapserver::mapping
