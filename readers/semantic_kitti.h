// SemanticKITTI per-point labels (`labels/NNNNNN.label`) and the mapping of its classes onto our
// dynamic object types.
// Thread-safety: free functions without shared state.
#pragma once

#include <cstdint>
#include <optional>
#include <string>
#include <string_view>
#include <vector>

#include "common/dynamic_probabilities.h"
#include "common/status.h"

namespace mapserver::readers {

// One point's label: a little-endian uint32 whose low 16 bits are the semantic class and whose
// high 16 bits are the instance id (temporally consistent within a sequence).
struct SemanticLabel {
  uint16_t semantic_class = 0;
  uint16_t instance_id = 0;
};

// SemanticKITTI class ids used by name in the code.
inline constexpr uint16_t kSemanticUnlabeled = 0;
inline constexpr uint16_t kSemanticOutlier = 1;
inline constexpr uint16_t kSemanticCar = 10;
inline constexpr uint16_t kSemanticRoad = 40;
inline constexpr uint16_t kSemanticParking = 44;
inline constexpr uint16_t kSemanticMovingFirst = 252;  // moving-car
inline constexpr uint16_t kSemanticMovingLast = 259;   // moving-other-vehicle

// Reads a `.label` file, one label per point in the order of the matching `.bin`.
// `expected_points`, when given, is the point count of that scan and must match.
// Errors: NOT_FOUND for a missing file; DATA_LOSS when the size is not a multiple of 4 (names the
// offset of the partial record) or when there are fewer labels than expected; INVALID_ARGUMENT
// when there are more (names the offset of the first extra label).
StatusOr<std::vector<SemanticLabel>> ReadSemanticKittiLabels(
    const std::string& path, std::optional<size_t> expected_points = std::nullopt);

// Same on bytes in memory; `name` stands for the file in error messages.
StatusOr<std::vector<SemanticLabel>> ParseSemanticKittiLabels(
    std::string_view data, const std::string& name,
    std::optional<size_t> expected_points = std::nullopt);

// Our dynamic object type of a SemanticKITTI class:
// - moving classes 252..259 -> kMoving;
// - car 10, bicycle 11, bus 13, motorcycle 15, on-rails 16, truck 18, other-vehicle 20,
//   person 30, bicyclist 31, motorcyclist 32 -> kMovable. The issue listed car, truck, bicycle,
//   motorcycle, person, bicyclist, motorcyclist and other-vehicle; bus and on-rails (trams)
//   are added deliberately, since a parked bus or a tram at a stop is just as able to move;
// - everything else (road, building, vegetation, unlabeled, outlier, ...) -> kStatic.
DynamicType DynamicTypeOfSemanticClass(uint16_t semantic_class);

// True for the moving classes 252..259.
bool IsMovingSemanticClass(uint16_t semantic_class);
// True for 0 unlabeled and 1 outlier, which training code usually ignores.
bool IsUnlabeledSemanticClass(uint16_t semantic_class);
// True for 40 road and 44 parking (drivable surface, for road / non-road classification).
bool IsRoadSemanticClass(uint16_t semantic_class);

}  // namespace mapserver::readers
