// Per-point probabilities of the three dynamic object types (thesis ch. 4, 5, 7.3.1).
// Thread-safety: plain value types.
#pragma once

#include <array>
#include <cstdint>
#include <string_view>
#include <vector>

namespace mapserver {

// static: never moves (building, road, pole); movable: can move but does not now (parked car,
// standing person); moving: moves during the observation.
enum class DynamicType : uint8_t { kStatic = 0, kMovable = 1, kMoving = 2 };
inline constexpr int kNumDynamicTypes = 3;

std::string_view DynamicTypeName(DynamicType type);

struct DynamicProbabilities {
  float p_static = 1.f;
  float p_movable = 0.f;
  float p_moving = 0.f;

  static DynamicProbabilities Certain(DynamicType type);
  // From three non-negative weights; all-zero or non-finite weights give the uniform distribution.
  static DynamicProbabilities Normalized(float w_static, float w_movable, float w_moving);

  float operator[](DynamicType type) const;
  DynamicType MostLikely() const;
  // True when every entry is finite, in [0, 1], and they sum to 1 within `tolerance`.
  bool IsValid(float tolerance = 1e-4f) const;
};

// One entry per point of a scan, in the scan's point order.
using DynamicProbabilitiesPerPoint = std::vector<DynamicProbabilities>;

}  // namespace mapserver
