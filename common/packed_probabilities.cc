#include "common/packed_probabilities.h"

#include <algorithm>
#include <cmath>
#include <cstdint>

namespace mapserver {
namespace {

uint8_t Steps(float p) { return static_cast<uint8_t>(std::lround(std::clamp(p, 0.f, 1.f) * 255.f)); }

}  // namespace

std::string PackProbabilities(const DynamicProbabilitiesPerPoint& probabilities) {
  std::string out(probabilities.size() * kPackedProbabilityBytes, '\0');
  for (size_t i = 0; i < probabilities.size(); ++i) {
    const DynamicProbabilities p =
        probabilities[i].IsValid(1e-3f) ? probabilities[i] : DynamicProbabilities::Normalized(1.f, 1.f, 1.f);
    const uint8_t p_static = Steps(p.p_static);
    // Rounding both up may pass 255: p_movable gives way.
    const uint8_t p_movable = std::min<uint8_t>(Steps(p.p_movable), static_cast<uint8_t>(255 - p_static));
    out[2 * i] = static_cast<char>(p_static);
    out[2 * i + 1] = static_cast<char>(p_movable);
  }
  return out;
}

StatusOr<DynamicProbabilitiesPerPoint> UnpackProbabilities(std::string_view bytes, size_t point_count,
                                                           std::string_view field) {
  if (bytes.size() != point_count * kPackedProbabilityBytes) {
    return InvalidArgumentError(std::string(field) + ": expected " + std::to_string(kPackedProbabilityBytes) +
                                " bytes per point (" + std::to_string(point_count * kPackedProbabilityBytes) +
                                "), got " + std::to_string(bytes.size()));
  }
  DynamicProbabilitiesPerPoint out(point_count);
  for (size_t i = 0; i < point_count; ++i) {
    const unsigned p_static = static_cast<unsigned char>(bytes[2 * i]);
    const unsigned p_movable = static_cast<unsigned char>(bytes[2 * i + 1]);
    if (p_static + p_movable > 255) {
      return InvalidArgumentError(std::string(field) + "[" + std::to_string(i) +
                                  "]: p_static + p_movable must be at most 255 (got " + std::to_string(p_static) +
                                  " + " + std::to_string(p_movable) + ")");
    }
    out[i].p_static = static_cast<float>(p_static) / 255.f;
    out[i].p_movable = static_cast<float>(p_movable) / 255.f;
    out[i].p_moving = static_cast<float>(255 - p_static - p_movable) / 255.f;
  }
  return out;
}

}  // namespace mapserver
