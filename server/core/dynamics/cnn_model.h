// The range-image CNN of thesis ch. 5.3 / 7.3.1, run in C++ through OpenCV dnn from an ONNX file
// exported by training/cnn (no Python at run time). The model file `X.onnx` comes with `X.json`:
// input channels in order (names of RangeImage modalities: "range_diff", "intensity", "height",
// "range", and "precomp_motion" = the motion prior), per channel an optional upper clamp
// (`channel_clip_max`, for the heavy-tailed rangeDiff), then the mean subtracted and the scale
// divided before inference, class count (3: static, movable, moving), image size it expects.
// Outputs are the softmax probabilities per pixel.
//
// When the network ends in the block of training/cnn/cnn_net.py (2x2 stride-2 transposed conv,
// concat with a skip, 1x1 conv + ReLU, 1x1 head, softmax over classes), OpenCV runs it only up to
// that block's two inputs and `OutputTail` (cnn_output_tail.h) computes the rest with the same
// weights: 13-16 of 55-56 ms less per 64 x 2048 image (cnn_inference_bench, one thread). Load
// checks the two agree (max abs difference 1e-4 on a random input) and runs the whole network in
// OpenCV otherwise.
//
// Thread-safety: PredictPixels mutates the network state; one CnnModel per thread / stream.
#pragma once

#include <memory>
#include <span>
#include <string>
#include <vector>

#include "server/core/dynamics/range_image.h"
#include "common/status.h"

namespace mapserver::dynamics {

struct CnnModelInfo {
  std::vector<std::string> channels;
  std::vector<float> channel_means;
  std::vector<float> channel_scales;  // divided after the mean is subtracted (1 = none)
  // Upper clamp applied to the raw value before the mean (json `channel_clip_max`, optional;
  // null or absent = +infinity).
  std::vector<float> channel_clip_max;
  int num_classes = 3;
  RangeImageConfig image;  // the projection the model was trained on
  bool uses_motion_prior() const;
};

class CnnModel {
 public:
  ~CnnModel();
  CnnModel(CnnModel&&) noexcept;
  CnnModel& operator=(CnnModel&&) noexcept;

  struct Options {
    // Compute the network's output block in C++ when it has the known shape (see above).
    bool fuse_output_tail = true;
  };

  // Reads `onnx_path` and the `.json` beside it. Errors: NOT_FOUND, INVALID_ARGUMENT naming the
  // bad JSON field, INTERNAL when OpenCV rejects the network.
  static StatusOr<CnnModel> Load(const std::string& onnx_path, const Options& options);
  static StatusOr<CnnModel> Load(const std::string& onnx_path) { return Load(onnx_path, Options{}); }
  const CnnModelInfo& info() const;
  // True when inference ends in OutputTail instead of OpenCV's last layers.
  bool fused_output_tail() const;

  // The 1 x C x H x W input tensor (normalised), C-order. `motion_pixels` (one per pixel) is
  // required when the model uses the motion prior; empty means "no motion evidence" (zeros).
  std::vector<float> BuildInput(const RangeImage& image, std::span<const float> motion_pixels) const;
  // Per pixel num_classes probabilities, pixel-major (pixel * num_classes + class).
  // Errors: INVALID_ARGUMENT when the image size differs from info().image or motion_pixels has
  // the wrong size; INTERNAL when inference fails.
  StatusOr<std::vector<float>> PredictPixels(const RangeImage& image, std::span<const float> motion_pixels);

 private:
  struct Impl;
  explicit CnnModel(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

}  // namespace mapserver::dynamics
