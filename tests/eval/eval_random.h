// Seeded random numbers for the evaluations: the standard-specified std::mt19937_64 sequence with
// conversions of our own, so a seed gives the same numbers with every standard library.
// Thread-safety: one EvalRng per thread.
#pragma once

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <numbers>
#include <random>
#include <utility>
#include <vector>

namespace mapserver::eval {

// splitmix64 finaliser: decorrelates seeds that differ in a few bits (seed, scan index, ...).
inline uint64_t MixSeed(uint64_t a, uint64_t b) {
  uint64_t z = a + 0x9E3779B97F4A7C15ull * (b + 1);
  z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
  z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
  return z ^ (z >> 31);
}

class EvalRng {
 public:
  explicit EvalRng(uint64_t seed) : engine_(seed) {}

  // Uniform in [0, 1).
  double Uniform() { return static_cast<double>(engine_() >> 11) * 0x1.0p-53; }

  // Uniform in [0, n) for n > 0, by rejection (no modulo bias).
  uint64_t Below(uint64_t n) {
    const uint64_t limit = UINT64_MAX - UINT64_MAX % n;
    uint64_t x;
    do {
      x = engine_();
    } while (x >= limit);
    return x % n;
  }

  double StandardNormal() {
    const double r = std::sqrt(-2.0 * std::log(1.0 - Uniform()));
    return r * std::cos(2.0 * std::numbers::pi * Uniform());
  }

  // Gamma(shape, 1): Marsaglia-Tsang squeeze for shape >= 1; shape < 1 by the power boost
  // Gamma(shape) = Gamma(shape + 1) * U^(1 / shape).
  double Gamma(double shape) {
    if (shape < 1.0) return Gamma(shape + 1.0) * std::pow(1.0 - Uniform(), 1.0 / shape);
    const double d = shape - 1.0 / 3.0;
    const double c = 1.0 / std::sqrt(9.0 * d);
    while (true) {
      const double x = StandardNormal();
      const double t = 1.0 + c * x;
      if (t <= 0.0) continue;
      const double v = t * t * t;
      const double u = 1.0 - Uniform();
      if (std::log(u) < 0.5 * x * x + d * (1.0 - v + std::log(v))) return d * v;
    }
  }

  // The first `count` entries of `v` become a uniform random sample without replacement of its
  // entries (partial Fisher-Yates); count is clamped to v.size().
  template <typename T>
  void SampleFront(std::vector<T>& v, size_t count) {
    count = std::min(count, v.size());
    for (size_t i = 0; i < count; ++i) std::swap(v[i], v[i + Below(v.size() - i)]);
  }

 private:
  std::mt19937_64 engine_;
};

}  // namespace mapserver::eval
