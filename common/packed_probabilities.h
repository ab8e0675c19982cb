// The wire layout of per-point dynamic probabilities estimated on the robot
// (ScanFrame.probabilities, ingest.proto): 2 bytes per point, uint8 p_static then uint8
// p_movable, in steps of 1/255; p_moving is what they leave (255 - both, over 255). So a
// point's three probabilities sum to exactly 1 and the pair must not exceed 255. The client
// encodes, the server decodes and validates.
// Thread-safety: pure functions.
#pragma once

#include <cstddef>
#include <string>
#include <string_view>

#include "common/dynamic_probabilities.h"
#include "common/status.h"

namespace mapserver {

inline constexpr size_t kPackedProbabilityBytes = 2;

// Each point's probabilities rounded to 1/255 (p_static and p_movable; p_moving takes the rest).
// Invalid entries (DynamicProbabilities::IsValid false) are packed as uniform.
std::string PackProbabilities(const DynamicProbabilitiesPerPoint& probabilities);

// The probabilities of `point_count` points. INVALID_ARGUMENT naming `field` when `bytes` is
// not 2 bytes per point, or naming `field`[i] when a point's pair exceeds 255.
StatusOr<DynamicProbabilitiesPerPoint> UnpackProbabilities(std::string_view bytes, size_t point_count,
                                                           std::string_view field = "probabilities");

}  // namespace mapserver
