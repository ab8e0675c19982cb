#include "readers/semantic_kitti.h"

#include "readers/file_util.h"

namespace mapserver::readers {

StatusOr<std::vector<SemanticLabel>> ParseSemanticKittiLabels(
    std::string_view data, const std::string& name, std::optional<size_t> expected_points) {
  using Result = StatusOr<std::vector<SemanticLabel>>;
  return GuardExceptions<Result>(name, [&]() -> Result {
    const size_t count = data.size() / 4;
    if (data.size() % 4 != 0) {
      return ErrorAtOffset(StatusCode::kDataLoss, name, count * 4,
                           "partial label record (file size " + std::to_string(data.size()) +
                               " is not a multiple of 4)");
    }
    if (expected_points && count < *expected_points) {
      return ErrorAtOffset(StatusCode::kDataLoss, name, data.size(),
                           "file ends after " + std::to_string(count) + " labels, the scan has " +
                               std::to_string(*expected_points) + " points");
    }
    if (expected_points && count > *expected_points) {
      return ErrorAtOffset(StatusCode::kInvalidArgument, name, *expected_points * 4,
                           "file holds " + std::to_string(count) + " labels, the scan has only " +
                               std::to_string(*expected_points) + " points");
    }
    std::vector<SemanticLabel> labels(count);
    for (size_t i = 0; i < count; ++i) {
      const uint32_t raw = LoadLittleEndian<uint32_t>(data.data() + i * 4);
      labels[i].semantic_class = static_cast<uint16_t>(raw & 0xFFFFu);
      labels[i].instance_id = static_cast<uint16_t>(raw >> 16);
    }
    return labels;
  });
}

StatusOr<std::vector<SemanticLabel>> ReadSemanticKittiLabels(
    const std::string& path, std::optional<size_t> expected_points) {
  StatusOr<std::string> data = ReadFileToString(path);
  if (!data.ok()) return data.status();
  return ParseSemanticKittiLabels(*data, path, expected_points);
}

bool IsMovingSemanticClass(uint16_t semantic_class) {
  return semantic_class >= kSemanticMovingFirst && semantic_class <= kSemanticMovingLast;
}

DynamicType DynamicTypeOfSemanticClass(uint16_t semantic_class) {
  if (IsMovingSemanticClass(semantic_class)) return DynamicType::kMoving;
  switch (semantic_class) {
    case 10:  // car
    case 11:  // bicycle
    case 13:  // bus (added deliberately, see the header)
    case 15:  // motorcycle
    case 16:  // on-rails (added deliberately, see the header)
    case 18:  // truck
    case 20:  // other-vehicle
    case 30:  // person
    case 31:  // bicyclist
    case 32:  // motorcyclist
      return DynamicType::kMovable;
    default:
      return DynamicType::kStatic;
  }
}

bool IsUnlabeledSemanticClass(uint16_t semantic_class) {
  return semantic_class == kSemanticUnlabeled || semantic_class == kSemanticOutlier;
}

bool IsRoadSemanticClass(uint16_t semantic_class) {
  return semantic_class == kSemanticRoad || semantic_class == kSemanticParking;
}

}  // namespace mapserver::readers
