// SqueezeSeg range images stored as NumPy `.npy` (format v1/v2 header, float32 '<f4', C order,
// shape (H, W, 6); SqueezeSeg's KITTI samples are 64 x 512).
// Thread-safety: plain value types and free functions.
#pragma once

#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

#include "common/status.h"

namespace mapserver::readers {

// Channels per pixel, in storage order.
enum class SqueezeSegChannel : int { kX = 0, kY = 1, kZ = 2, kIntensity = 3, kRange = 4, kLabel = 5 };
inline constexpr int kSqueezeSegChannels = 6;

// Labels of channel 5 (derived from KITTI boxes; moving and parked are not distinguished).
enum class SqueezeSegLabel : int { kBackground = 0, kCar = 1, kPedestrian = 2, kCyclist = 3 };

// One range image. Row r is a laser ring (top to bottom), column c an azimuth bin (front ~90°).
// x, y, z in the Velodyne frame [m], intensity 0..1, range [m] (0: empty pixel), label as above.
struct SqueezeSegImage {
  int height = 0;
  int width = 0;
  std::vector<float> data;  // height * width * 6, C order

  float At(int row, int col, SqueezeSegChannel channel) const {
    return data[(static_cast<size_t>(row) * static_cast<size_t>(width) + static_cast<size_t>(col)) *
                    kSqueezeSegChannels +
                static_cast<size_t>(channel)];
  }
  bool IsValid(int row, int col) const { return At(row, col, SqueezeSegChannel::kRange) > 0.f; }
  // The label of a pixel, rounded to the nearest integer.
  int Label(int row, int col) const;
};

// Parses a `.npy` range image. The header must say descr '<f4', fortran_order False and a 3-D
// shape whose last dimension is 6. Errors: INVALID_ARGUMENT for a bad magic, version or header
// (names the byte offset), DATA_LOSS when the data ends early (names the offset of the first
// missing byte). Bytes after the data are ignored.
StatusOr<SqueezeSegImage> ParseSqueezeSegNpy(std::string_view data, const std::string& name);
StatusOr<SqueezeSegImage> ReadSqueezeSegNpy(const std::string& path);

}  // namespace mapserver::readers
