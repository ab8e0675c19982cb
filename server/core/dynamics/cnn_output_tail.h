// The last block of the range-image CNN (training/cnn/cnn_net.py `up1` + `head` + softmax),
// evaluated in C++ instead of OpenCV dnn:
//
//   t      = ConvTranspose 2x2 stride 2 (y)            y: Cy x H/2 x W/2 -> t: Ct x H x W
//   f      = ReLU(Conv1x1([t; skip]) + fuse bias)      skip: Cs x H x W   -> f: Cf x H x W
//   logits = Conv1x1(f) + head bias                                       -> K x H x W
//   p      = softmax over the K classes, per pixel
//
// Why: at the full 64 x 2048 resolution OpenCV spends ~21 ms of a ~60 ms inference on these few
// layers (the transposed convolution alone ~9 ms, the softmax with its two transposes ~5 ms), and
// writes four full-resolution tensors. The transposed convolution and the fuse convolution's
// first Ct inputs are both linear, so they fold into one weight per output phase (row parity a,
// column parity b): f = ReLU(U[a][b] y(i, j) + S skip(p) + bias'). One pass per image row then
// reads y and skip once and writes the pixel-major probabilities (a prototype of this loop: 5.3
// ms with AVX2, 10 ms with SSE2 only; the AVX2 clone is taken where the CPU has it).
//
// Weights are plain arrays so the folding is tested against the unfolded layers without OpenCV
// (cnn_output_tail_test); CnnModel reads them out of the ONNX graph and checks the whole at load.
#pragma once

#include <span>
#include <vector>

#include "common/status.h"

namespace mapserver::dynamics {

// The block's weights as stored in the ONNX graph (C-order, PyTorch layouts).
struct OutputTailLayers {
  int y_channels = 0;      // Cy: input channels of the transposed convolution
  int up_channels = 0;     // Ct: its output channels
  int skip_channels = 0;   // Cs: channels of the skip tensor concatenated after them
  int fuse_channels = 0;   // Cf: output channels of the 1x1 fuse convolution
  int classes = 0;         // K
  std::vector<float> up_weights;    // Cy x Ct x 2 x 2 (ConvTranspose)
  std::vector<float> up_bias;       // Ct
  std::vector<float> fuse_weights;  // Cf x (Ct + Cs) (1x1 conv on the concatenation [t; skip])
  std::vector<float> fuse_bias;     // Cf (BatchNorm already folded in by the exporter)
  std::vector<float> head_weights;  // K x Cf
  std::vector<float> head_bias;     // K
};

// The folded weights ApplyOutputTail runs.
class OutputTail {
 public:
  // INVALID_ARGUMENT naming the array whose size does not match the channel counts.
  static StatusOr<OutputTail> Fold(const OutputTailLayers& layers);

  int y_channels() const { return cy_; }
  int skip_channels() const { return cs_; }
  int classes() const { return k_; }

  // y: Cy x (height/2) x (width/2), skip: Cs x height x width (C-order planes); height and width
  // even. Writes height * width * K probabilities, pixel-major (pixel * K + class). Rows run on
  // cv::parallel_for_ (so cv::setNumThreads bounds them like the rest of the inference).
  // INVALID_ARGUMENT for an odd size or an output span of another size.
  Status Apply(const float* y, const float* skip, int height, int width, std::span<float> probabilities) const;

 private:
  int cy_ = 0, cs_ = 0, cf_ = 0, k_ = 0;
  std::vector<float> up_;       // [a][b][Cf][Cy]: fuse weights times the transposed conv's phase (a, b)
  std::vector<float> skip_;     // [Cf][Cs]
  std::vector<float> bias_;     // [Cf]: fuse bias + fuse weights times the transposed conv's bias
  std::vector<float> head_;     // [K][Cf]
  std::vector<float> head_bias_;  // [K]
};

}  // namespace mapserver::dynamics
