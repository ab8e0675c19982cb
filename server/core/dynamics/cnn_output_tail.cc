#include "server/core/dynamics/cnn_output_tail.h"

#include <algorithm>
#include <cmath>
#include <string>
#include <opencv2/core.hpp>

namespace mapserver::dynamics {
namespace {

// Columns per step: the Cf x kChunk fuse activations stay in L1.
constexpr int kChunk = 256;

// One AVX2 + FMA build (x86-64-v3) beside the baseline one, chosen at load by the CPU.
#if defined(__GNUC__) && !defined(__clang__) && defined(__x86_64__)
#define MAPSERVER_TAIL_CLONES __attribute__((target_clones("arch=x86-64-v3", "default")))
#else
#define MAPSERVER_TAIL_CLONES
#endif

struct RowArgs {
  int cy, cs, cf, k;
  const float* up;  // [a][b][cf][cy]
  const float* skip_w;
  const float* bias;
  const float* head;
  const float* head_bias;
  int width;
};

// Row `row` of the output: y_row = row (row / 2) of every y plane (stride y_plane), skip_row = row
// `row` of every skip plane (stride skip_plane). `f` holds cf * kChunk floats, `logits` k * kChunk.
MAPSERVER_TAIL_CLONES
void TailRow(const RowArgs& w, int row, const float* y_row, size_t y_plane, const float* skip_row, size_t skip_plane,
             float* f, float* logits, float* out) {
  const int a = row & 1;
  const float* up_even = w.up + static_cast<size_t>(a * 2 + 0) * w.cf * w.cy;
  const float* up_odd = w.up + static_cast<size_t>(a * 2 + 1) * w.cf * w.cy;
  for (int x0 = 0; x0 < w.width; x0 += kChunk) {
    const int n = std::min(kChunk, w.width - x0);  // even, as width is
    const int half = n / 2;
    for (int o = 0; o < w.cf; ++o) {
      float* fo = f + static_cast<size_t>(o) * kChunk;
      const float b = w.bias[o];
      for (int x = 0; x < n; ++x) fo[x] = b;
      for (int c = 0; c < w.cy; ++c) {
        const float* yc = y_row + c * y_plane + x0 / 2;
        const float u0 = up_even[o * w.cy + c];
        const float u1 = up_odd[o * w.cy + c];
        for (int j = 0; j < half; ++j) {
          fo[2 * j] += u0 * yc[j];
          fo[2 * j + 1] += u1 * yc[j];
        }
      }
      for (int c = 0; c < w.cs; ++c) {
        const float* sc = skip_row + c * skip_plane + x0;
        const float s = w.skip_w[o * w.cs + c];
        for (int x = 0; x < n; ++x) fo[x] += s * sc[x];
      }
      for (int x = 0; x < n; ++x) fo[x] = std::max(fo[x], 0.f);
    }
    for (int k = 0; k < w.k; ++k) {
      float* lk = logits + static_cast<size_t>(k) * kChunk;
      const float b = w.head_bias[k];
      for (int x = 0; x < n; ++x) lk[x] = b;
      for (int o = 0; o < w.cf; ++o) {
        const float h = w.head[k * w.cf + o];
        const float* fo = f + static_cast<size_t>(o) * kChunk;
        for (int x = 0; x < n; ++x) lk[x] += h * fo[x];
      }
    }
    float* px = out + static_cast<size_t>(x0) * w.k;
    for (int x = 0; x < n; ++x) {
      float m = logits[x];
      for (int k = 1; k < w.k; ++k) m = std::max(m, logits[k * kChunk + x]);
      float sum = 0.f;
      for (int k = 0; k < w.k; ++k) {
        const float e = std::exp(logits[k * kChunk + x] - m);
        px[x * w.k + k] = e;
        sum += e;
      }
      const float inv = 1.f / sum;
      for (int k = 0; k < w.k; ++k) px[x * w.k + k] *= inv;
    }
  }
}

Status SizeError(const char* field, size_t got, size_t expected) {
  return InvalidArgumentError("cnn output tail: " + std::string(field) + " has " + std::to_string(got) +
                              " values, expected " + std::to_string(expected));
}

}  // namespace

StatusOr<OutputTail> OutputTail::Fold(const OutputTailLayers& l) {
  if (l.y_channels <= 0 || l.up_channels <= 0 || l.skip_channels < 0 || l.fuse_channels <= 0 || l.classes <= 0) {
    return InvalidArgumentError("cnn output tail: channel counts must be positive");
  }
  const size_t cy = l.y_channels, ct = l.up_channels, cs = l.skip_channels, cf = l.fuse_channels, k = l.classes;
  const std::pair<const std::vector<float>*, std::pair<const char*, size_t>> checks[] = {
      {&l.up_weights, {"up_weights", cy * ct * 4}},     {&l.up_bias, {"up_bias", ct}},
      {&l.fuse_weights, {"fuse_weights", cf * (ct + cs)}}, {&l.fuse_bias, {"fuse_bias", cf}},
      {&l.head_weights, {"head_weights", k * cf}},      {&l.head_bias, {"head_bias", k}}};
  for (const auto& [array, want] : checks) {
    if (array->size() != want.second) return SizeError(want.first, array->size(), want.second);
  }
  OutputTail t;
  t.cy_ = l.y_channels;
  t.cs_ = l.skip_channels;
  t.cf_ = l.fuse_channels;
  t.k_ = l.classes;
  t.up_.assign(4 * cf * cy, 0.f);
  for (size_t a = 0; a < 2; ++a) {
    for (size_t b = 0; b < 2; ++b) {
      for (size_t o = 0; o < cf; ++o) {
        for (size_t c = 0; c < cy; ++c) {
          double sum = 0.0;
          for (size_t u = 0; u < ct; ++u) {
            sum += static_cast<double>(l.fuse_weights[o * (ct + cs) + u]) * static_cast<double>(l.up_weights[((c * ct + u) * 2 + a) * 2 + b]);
          }
          t.up_[((a * 2 + b) * cf + o) * cy + c] = static_cast<float>(sum);
        }
      }
    }
  }
  t.skip_.resize(cf * cs);
  t.bias_.resize(cf);
  for (size_t o = 0; o < cf; ++o) {
    double bias = static_cast<double>(l.fuse_bias[o]);
    for (size_t u = 0; u < ct; ++u) {
      bias += static_cast<double>(l.fuse_weights[o * (ct + cs) + u]) * static_cast<double>(l.up_bias[u]);
    }
    t.bias_[o] = static_cast<float>(bias);
    for (size_t c = 0; c < cs; ++c) t.skip_[o * cs + c] = l.fuse_weights[o * (ct + cs) + ct + c];
  }
  t.head_ = l.head_weights;
  t.head_bias_ = l.head_bias;
  return t;
}

Status OutputTail::Apply(const float* y, const float* skip, int height, int width, std::span<float> probabilities) const {
  if (height <= 0 || width <= 0 || height % 2 != 0 || width % 2 != 0) {
    return InvalidArgumentError("cnn output tail: image " + std::to_string(height) + "x" + std::to_string(width) +
                                " must have a positive even height and width");
  }
  const size_t want = static_cast<size_t>(height) * width * k_;
  if (probabilities.size() != want) return SizeError("probabilities", probabilities.size(), want);
  const RowArgs args{cy_, cs_, cf_, k_, up_.data(), skip_.data(), bias_.data(), head_.data(), head_bias_.data(), width};
  const size_t y_plane = static_cast<size_t>(height / 2) * (width / 2);
  const size_t skip_plane = static_cast<size_t>(height) * width;
  float* out = probabilities.data();
  cv::parallel_for_(cv::Range(0, height), [&](const cv::Range& rows) {
    std::vector<float> f(static_cast<size_t>(cf_) * kChunk), logits(static_cast<size_t>(k_) * kChunk);
    for (int r = rows.start; r < rows.end; ++r) {
      TailRow(args, r, y + static_cast<size_t>(r / 2) * (width / 2), y_plane, skip + static_cast<size_t>(r) * width,
              skip_plane, f.data(), logits.data(), out + static_cast<size_t>(r) * width * k_);
    }
  });
  return Status::Ok();
}

}  // namespace mapserver::dynamics
