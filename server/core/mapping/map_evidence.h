// Map-aware motion evidence (issue 19): what the map already knows at each point of a new scan,
// read before the scan is committed, and its fusion with a single-scan estimator's per-point
// probabilities.
//
// Evidence per point, from the cell the point falls in (all zero for a cell the map does not
// know, so such a point keeps the estimator's probabilities exactly):
//   kKnown        1 for a known cell
//   kFreeSeen     log(1 + misses) when the cell's segment since its last break has no hit: rays
//                 of earlier scans passed through it, so whatever is there now arrived since.
//                 With a free radius r > 0 the least of it over the (2r+1)^3 cells around the
//                 point's cell, a neighbour with hits or never observed giving 0 (so a point on
//                 a surface that a ray grazed is not taken for one in free space)
//   kRichStatic   for a cell with hits: its most recent segment's type distribution (eq. 7.10
//   kRichMovable    without the miss bin), one feature per type
//   kRichMoving
//   kRichMiss     for a cell with hits: the miss share of its mean histogram
//   kRichHits     for a cell with hits: log(1 + hits) since the last break
//
// Fusion, Bayes in log-odds with static as the reference class:
//   log p'(k) = log p(k) + sum_j w[k][j] f_j  (+ normalisation),  w[static] = 0,
// i.e. the estimator's posterior times a likelihood ratio of the map's evidence, whose weights
// are fitted on labelled scans (training/map_evidence). It works with any estimator: the map
// evidence does not depend on how the scan was estimated, only on what the map holds.
//
// Thread-safety: the model is a plain value; ReadMapEvidence reads the map through its
// thread-safe readers.
#pragma once

#include <array>
#include <cstddef>
#include <optional>
#include <span>
#include <string>
#include <string_view>
#include <vector>

#include "common/dynamic_probabilities.h"
#include "common/pose.h"
#include "common/scan.h"
#include "common/status.h"
#include "server/core/mapping/cell.h"

namespace mapserver::mapping {

class MultiClassMap;

enum MapEvidenceFeature : size_t {
  kKnown = 0,
  kFreeSeen,
  kRichStatic,
  kRichMovable,
  kRichMoving,
  kRichMiss,
  kRichHits,
  kNumMapEvidenceFeatures,
};
using MapEvidence = std::array<float, kNumMapEvidenceFeatures>;
// The features' names, in order (model files, reports).
const std::array<const char*, kNumMapEvidenceFeatures>& MapEvidenceFeatureNames();

// The evidence of one cell (nullopt: unknown, all zero).
MapEvidence EvidenceOfCell(const std::optional<CellEstimate>& cell);

// The evidence at every point of a scan (points in the sensor frame, posed by T_map_sensor), in
// point order; non-finite points get none. Each distinct cell is read once, in one batched read
// of the map (MultiClassMap::ReadCells).
inline constexpr int kDefaultFreeRadiusCells = 1;
std::vector<MapEvidence> ReadMapEvidence(const MultiClassMap& map, std::span<const PointXYZI> points_sensor,
                                         const Transform3d& T_map_sensor,
                                         int free_radius_cells = kDefaultFreeRadiusCells);

struct MapEvidenceModel {
  // The free radius the weights were fitted with (ReadMapEvidence).
  int free_radius_cells = kDefaultFreeRadiusCells;
  // weights[0] for movable, weights[1] for moving; static is the reference (0).
  std::array<std::array<float, kNumMapEvidenceFeatures>, 2> weights{};
};

// The fused probabilities of one point (see the header comment). p entries are floored at
// kMinLogProbability before the log, as the map's product merge does.
DynamicProbabilities FuseMapEvidence(const MapEvidenceModel& model, const DynamicProbabilities& p,
                                     const MapEvidence& evidence);
// In place for a whole scan (probabilities.size() == evidence.size()).
void FuseMapEvidence(const MapEvidenceModel& model, std::span<const MapEvidence> evidence,
                     std::span<DynamicProbabilities> probabilities);

// The model file (JSON, "format": "mapserver-map-evidence-1"): the weights by class and feature
// name, plus whatever the fit recorded under "training". INVALID_ARGUMENT naming the field for a
// malformed file, NOT_FOUND for a missing one.
StatusOr<MapEvidenceModel> ParseMapEvidenceModel(std::string_view json_text);
StatusOr<MapEvidenceModel> LoadMapEvidenceModel(const std::string& path);
// `training_json`: a JSON object text stored as "training" (provenance), or empty.
std::string MapEvidenceModelJson(const MapEvidenceModel& model, std::string_view training_json);

}  // namespace mapserver::mapping
