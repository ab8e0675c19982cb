// OutputTail (the CNN's last block in C++) against the block computed layer by layer as
// training/cnn/cnn_net.py defines it, with random (synthetic) weights and activations.
#include "server/core/dynamics/cnn_output_tail.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <random>

namespace mapserver::dynamics {
namespace {

std::vector<float> Random(size_t n, std::mt19937& rng, float scale) {
  std::normal_distribution<float> d(0.f, scale);
  std::vector<float> v(n);
  for (float& x : v) x = d(rng);
  return v;
}

OutputTailLayers RandomLayers(int cy, int ct, int cs, int cf, int k, std::mt19937& rng) {
  OutputTailLayers l;
  l.y_channels = cy;
  l.up_channels = ct;
  l.skip_channels = cs;
  l.fuse_channels = cf;
  l.classes = k;
  l.up_weights = Random(static_cast<size_t>(cy) * ct * 4, rng, 0.4f);
  l.up_bias = Random(ct, rng, 0.2f);
  l.fuse_weights = Random(static_cast<size_t>(cf) * (ct + cs), rng, 0.4f);
  l.fuse_bias = Random(cf, rng, 0.2f);
  l.head_weights = Random(static_cast<size_t>(k) * cf, rng, 0.6f);
  l.head_bias = Random(k, rng, 0.2f);
  return l;
}

// Layer by layer, unfolded, double accumulators: transposed conv 2x2 stride 2, concat [t; skip],
// 1x1 conv + ReLU, 1x1 head, softmax over classes. Pixel-major output.
std::vector<double> Reference(const OutputTailLayers& l, const std::vector<float>& y, const std::vector<float>& skip,
                              int h, int w) {
  const int hy = h / 2, wy = w / 2, ct = l.up_channels, cs = l.skip_channels;
  std::vector<double> t(static_cast<size_t>(ct) * h * w);
  for (int u = 0; u < ct; ++u) {
    for (int r = 0; r < h; ++r) {
      for (int x = 0; x < w; ++x) {
        double v = l.up_bias[u];
        for (int c = 0; c < l.y_channels; ++c) {
          v += static_cast<double>(l.up_weights[((static_cast<size_t>(c) * ct + u) * 2 + (r & 1)) * 2 + (x & 1)]) *
               static_cast<double>(y[(static_cast<size_t>(c) * hy + r / 2) * wy + x / 2]);
        }
        t[(static_cast<size_t>(u) * h + r) * w + x] = v;
      }
    }
  }
  std::vector<double> out(static_cast<size_t>(h) * w * l.classes);
  std::vector<double> f(l.fuse_channels), logits(l.classes);
  for (int r = 0; r < h; ++r) {
    for (int x = 0; x < w; ++x) {
      const size_t p = static_cast<size_t>(r) * w + x;
      for (int o = 0; o < l.fuse_channels; ++o) {
        double v = l.fuse_bias[o];
        for (int u = 0; u < ct; ++u) v += static_cast<double>(l.fuse_weights[static_cast<size_t>(o) * (ct + cs) + u]) * t[u * static_cast<size_t>(h) * w + p];
        for (int c = 0; c < cs; ++c) {
          v += static_cast<double>(l.fuse_weights[static_cast<size_t>(o) * (ct + cs) + ct + c]) *
               static_cast<double>(skip[c * static_cast<size_t>(h) * w + p]);
        }
        f[o] = std::max(v, 0.0);
      }
      double m = -1e300;
      for (int k = 0; k < l.classes; ++k) {
        double v = l.head_bias[k];
        for (int o = 0; o < l.fuse_channels; ++o) v += static_cast<double>(l.head_weights[static_cast<size_t>(k) * l.fuse_channels + o]) * f[o];
        logits[k] = v;
        m = std::max(m, v);
      }
      double sum = 0.0;
      for (int k = 0; k < l.classes; ++k) sum += std::exp(logits[k] - m);
      for (int k = 0; k < l.classes; ++k) out[p * l.classes + k] = std::exp(logits[k] - m) / sum;
    }
  }
  return out;
}

struct Shape {
  int cy, ct, cs, cf, k, h, w;
};

TEST(OutputTailTest, FoldedBlockEqualsTheLayersOneByOne) {
  // The committed network's shape, one with other channel counts on a width that is not a
  // multiple of the column chunk, and one with two classes.
  const Shape shapes[] = {{16, 16, 16, 16, 3, 8, 2048}, {12, 10, 7, 9, 3, 6, 300}, {5, 4, 3, 6, 2, 4, 18}};
  std::mt19937 rng(7);
  for (const Shape& s : shapes) {
    const OutputTailLayers layers = RandomLayers(s.cy, s.ct, s.cs, s.cf, s.k, rng);
    const std::vector<float> y = Random(static_cast<size_t>(s.cy) * (s.h / 2) * (s.w / 2), rng, 1.f);
    const std::vector<float> skip = Random(static_cast<size_t>(s.cs) * s.h * s.w, rng, 1.f);
    auto tail = OutputTail::Fold(layers);
    ASSERT_TRUE(tail.ok()) << tail.status().ToString();
    std::vector<float> p(static_cast<size_t>(s.h) * s.w * s.k, -1.f);
    ASSERT_TRUE(tail->Apply(y.data(), skip.data(), s.h, s.w, p).ok());
    const std::vector<double> want = Reference(layers, y, skip, s.h, s.w);
    double max_diff = 0.0;
    for (size_t i = 0; i < p.size(); ++i) max_diff = std::max(max_diff, std::abs(static_cast<double>(p[i]) - want[i]));
    EXPECT_LT(max_diff, 2e-5) << "shape cy " << s.cy << " w " << s.w;
    // Not all one class: the logits' spread makes the probabilities graded.
    double spread = 0.0;
    for (size_t i = 0; i < want.size(); ++i) spread = std::max(spread, want[i]);
    EXPECT_GT(spread, 0.9);
  }
}

TEST(OutputTailTest, WrongSizesAreInvalidArgumentNamingTheArray) {
  std::mt19937 rng(3);
  OutputTailLayers layers = RandomLayers(4, 4, 4, 4, 3, rng);
  layers.fuse_weights.pop_back();
  auto bad = OutputTail::Fold(layers);
  ASSERT_FALSE(bad.ok());
  EXPECT_EQ(bad.status().code(), StatusCode::kInvalidArgument);
  EXPECT_NE(bad.status().message().find("fuse_weights"), std::string::npos) << bad.status().message();

  auto tail = OutputTail::Fold(RandomLayers(4, 4, 4, 4, 3, rng));
  ASSERT_TRUE(tail.ok());
  const std::vector<float> y(4 * 2 * 4, 0.f), skip(4 * 4 * 8, 0.f);
  std::vector<float> p(4 * 8 * 3);
  EXPECT_TRUE(tail->Apply(y.data(), skip.data(), 4, 8, p).ok());
  std::vector<float> short_out(p.size() - 1);
  const Status wrong_out = tail->Apply(y.data(), skip.data(), 4, 8, short_out);
  EXPECT_EQ(wrong_out.code(), StatusCode::kInvalidArgument);
  EXPECT_NE(wrong_out.message().find("probabilities"), std::string::npos) << wrong_out.message();
  EXPECT_EQ(tail->Apply(y.data(), skip.data(), 3, 8, p).code(), StatusCode::kInvalidArgument);
}

}  // namespace
}  // namespace mapserver::dynamics
