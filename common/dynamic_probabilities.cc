#include "common/dynamic_probabilities.h"

#include <cmath>

namespace mapserver {

std::string_view DynamicTypeName(DynamicType type) {
  switch (type) {
    case DynamicType::kStatic: return "static";
    case DynamicType::kMovable: return "movable";
    case DynamicType::kMoving: return "moving";
  }
  return "unknown";
}

DynamicProbabilities DynamicProbabilities::Certain(DynamicType type) {
  DynamicProbabilities p{0.f, 0.f, 0.f};
  switch (type) {
    case DynamicType::kStatic: p.p_static = 1.f; break;
    case DynamicType::kMovable: p.p_movable = 1.f; break;
    case DynamicType::kMoving: p.p_moving = 1.f; break;
  }
  return p;
}

DynamicProbabilities DynamicProbabilities::Normalized(float w_static, float w_movable,
                                                      float w_moving) {
  const float sum = w_static + w_movable + w_moving;
  if (!std::isfinite(sum) || sum <= 0.f || w_static < 0.f || w_movable < 0.f || w_moving < 0.f) {
    return {1.f / 3.f, 1.f / 3.f, 1.f / 3.f};
  }
  return {w_static / sum, w_movable / sum, w_moving / sum};
}

float DynamicProbabilities::operator[](DynamicType type) const {
  switch (type) {
    case DynamicType::kStatic: return p_static;
    case DynamicType::kMovable: return p_movable;
    case DynamicType::kMoving: return p_moving;
  }
  return 0.f;
}

DynamicType DynamicProbabilities::MostLikely() const {
  if (p_moving > p_static && p_moving > p_movable) return DynamicType::kMoving;
  if (p_movable > p_static) return DynamicType::kMovable;
  return DynamicType::kStatic;
}

bool DynamicProbabilities::IsValid(float tolerance) const {
  for (float p : {p_static, p_movable, p_moving}) {
    if (!std::isfinite(p) || p < 0.f || p > 1.f) return false;
  }
  return std::fabs(p_static + p_movable + p_moving - 1.f) <= tolerance;
}

}  // namespace mapserver
