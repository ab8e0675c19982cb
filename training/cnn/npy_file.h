// Minimal NumPy `.npy` (format 1.0) files for the CNN data set: C-order little-endian float32
// ('<f4') and uint8 ('|u1') arrays of any rank. Written by export_cnn_dataset, read by the parity
// and smoke tests. Thread-safety: free functions.
#pragma once

#include <cstdint>
#include <span>
#include <string>
#include <vector>

#include "common/status.h"

namespace mapserver::training {

// Writes `values` with `shape` (product must equal values.size()). Errors: INVALID_ARGUMENT for
// a shape mismatch, INTERNAL when the file cannot be written.
Status WriteNpyFloat32(const std::string& path, std::span<const float> values, const std::vector<size_t>& shape);
Status WriteNpyUint8(const std::string& path, std::span<const uint8_t> values, const std::vector<size_t>& shape);

struct NpyFloat32 {
  std::vector<size_t> shape;
  std::vector<float> values;  // C order
};

// Reads a '<f4' (or '<f8', converted) C-order array. Errors: NOT_FOUND, DATA_LOSS for a
// malformed or truncated file, INVALID_ARGUMENT for another dtype or Fortran order.
StatusOr<NpyFloat32> ReadNpyFloat32(const std::string& path);

}  // namespace mapserver::training
