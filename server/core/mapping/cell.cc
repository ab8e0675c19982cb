#include "server/core/mapping/cell.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <limits>

namespace mapserver::mapping {
namespace {

DynamicProbabilities TypesOf(const Histogram4& h) {
  return DynamicProbabilities::Normalized(h[0], h[1], h[2]);
}

}  // namespace

Histogram4 MissHistogram(const MeasurementModel& model) {
  const float e = model.eps_hit;
  const float norm = 1.f / (1.f + 3.f * e);
  return {e * norm, e * norm, e * norm, norm};
}

RichCell RichCell::FromCompact(const CompactCell& c, const MeasurementModel& model) {
  RichCell r;
  if (c.scans > 0) {
    const MergedMeasurement miss = MakeMerged(MissHistogram(model));
    r.older_.count = c.scans;
    for (size_t i = 0; i < 4; ++i) r.older_.sum_z[i] = static_cast<double>(miss.z[i]) * c.scans;
    r.older_.sum_entropy = static_cast<double>(miss.entropy) * c.scans;
  }
  r.totals_.misses = c.misses;
  r.totals_.length_m = c.length_m;
  r.UpdateMean();
  return r;
}

RichCell RichCell::Restore(const OlderSummary& older, const CellTotals& totals,
                           uint32_t last_break_scan, std::span<const MergedMeasurement> window,
                           std::span<const ScanSide> side) {
  RichCell r;
  r.older_ = older;
  r.totals_ = totals;
  r.last_break_scan_ = last_break_scan;
  const size_t n = std::min({window.size(), side.size(), size_t{255}});
  r.Reserve(static_cast<uint32_t>(n));
  if (n > 0) {
    std::memcpy(r.buffer_.get(), window.data(), n * sizeof(MergedMeasurement));
    std::memcpy(r.buffer_.get() + r.capacity_ * sizeof(MergedMeasurement), side.data(),
                n * sizeof(ScanSide));
  }
  r.size_ = static_cast<uint8_t>(n);
  r.UpdateMean();
  return r;
}

void RichCell::Reserve(uint32_t capacity) {
  if (capacity <= capacity_) return;
  auto next = std::make_unique<std::byte[]>(capacity * (sizeof(MergedMeasurement) + sizeof(ScanSide)));
  if (size_ > 0) {
    std::memcpy(next.get(), buffer_.get(), size_ * sizeof(MergedMeasurement));
    std::memcpy(next.get() + capacity * sizeof(MergedMeasurement),
                buffer_.get() + capacity_ * sizeof(MergedMeasurement), size_ * sizeof(ScanSide));
  }
  buffer_ = std::move(next);
  capacity_ = static_cast<uint8_t>(capacity);
}

std::span<const MergedMeasurement> RichCell::window() const {
  if (size_ == 0) return {};
  return {reinterpret_cast<const MergedMeasurement*>(buffer_.get()), size_};
}

std::span<const ScanSide> RichCell::window_side() const {
  if (size_ == 0) return {};
  return {reinterpret_cast<const ScanSide*>(buffer_.get() + capacity_ * sizeof(MergedMeasurement)),
          size_};
}

void RichCell::DropFront(uint32_t n) {
  n = std::min<uint32_t>(n, size_);
  if (n == 0) return;
  auto* m = reinterpret_cast<MergedMeasurement*>(buffer_.get());
  auto* s = reinterpret_cast<ScanSide*>(buffer_.get() + capacity_ * sizeof(MergedMeasurement));
  const uint32_t rest = size_ - n;
  std::memmove(m, m + n, rest * sizeof(MergedMeasurement));
  std::memmove(s, s + n, rest * sizeof(ScanSide));
  size_ = static_cast<uint8_t>(rest);
}

void RichCell::RecomputeTotals() {
  totals_ = {};
  for (const ScanSide& s : window_side()) {
    totals_.hits += s.hits;
    totals_.misses += s.misses;
    totals_.static_weight += s.static_weight;
    totals_.length_m += s.length_m;
  }
}

bool RichCell::Push(const ScanCellUpdate& u, uint32_t scan, const MapConfig& config) {
  const MergedMeasurement merged = MakeMerged(MergeScan(u.acc, config.measurement));
  const ScanSide side{static_cast<float>(u.acc.hits), static_cast<float>(u.acc.misses),
                      u.acc.sum_p[0], u.length_m, scan};
  if (segment_count() == 0) last_break_scan_ = scan;
  if (size_ == capacity_) {
    if (capacity_ < config.break_window) {
      Reserve(std::min<uint32_t>(config.break_window, std::max<uint32_t>(2u, 2u * capacity_)));
    } else {
      // The oldest explicit measurement moves into the running sums of the older part.
      const MergedMeasurement& oldest = window().front();
      older_.Add(oldest);
      DropFront(1);
    }
  }
  auto* m = reinterpret_cast<MergedMeasurement*>(buffer_.get());
  auto* s = reinterpret_cast<ScanSide*>(buffer_.get() + capacity_ * sizeof(MergedMeasurement));
  m[size_] = merged;
  s[size_] = side;
  ++size_;
  totals_.hits += side.hits;
  totals_.misses += side.misses;
  totals_.static_weight += side.static_weight;
  totals_.length_m += side.length_m;

  const BreakParams params = config.EffectiveBreaks();
  if (params.method == BreakMethod::kNone) {
    UpdateMean();
    return false;
  }
  bool any = false;
  while (segment_count() > 1) {
    const std::optional<size_t> b = FindBreak(older_, window(), params);
    if (!b.has_value()) break;
    // Data before a detected break is discarded (ch. 7.3.3): the older part always, and the
    // window entries before the new segment's first measurement.
    older_ = {};
    DropFront(static_cast<uint32_t>(*b));
    RecomputeTotals();
    // A break leaves at least the newest measurement (FindBreak's index < window size).
    last_break_scan_ = reinterpret_cast<const ScanSide*>(buffer_.get() + capacity_ * sizeof(MergedMeasurement))->scan;
    any = true;
  }
  UpdateMean();
  return any;
}

CompactCell RichCell::ToCompact() const {
  return CompactCell::Saturating(totals_.misses, segment_count(), totals_.length_m);
}

void RichCell::UpdateMean() {
  std::array<double, 4> sum = older_.sum_z;
  for (const MergedMeasurement& m : window()) {
    for (size_t i = 0; i < 4; ++i) sum[i] += static_cast<double>(m.z[i]);
  }
  const double n = segment_count();
  mean_ = {};
  if (n <= 0) return;
  for (size_t i = 0; i < 4; ++i) mean_[i] = static_cast<float>(sum[i] / n);
}

size_t RichCell::HeapBytes() const {
  return buffer_ ? capacity_ * (sizeof(MergedMeasurement) + sizeof(ScanSide)) : 0;
}

namespace {

float ReflectionOf(const CellTotals& t) {  // eq. 7.11
  const float hm = t.hits + t.misses;
  return hm > 0.f ? t.hits / hm : 0.f;
}

// eq. 7.12-7.13: lambda = H / R is a rate per metre. The thesis prints exp(-lambda / c); we use
// the dimensionless exp(-lambda * c), the probability that a ray is stopped within one cell length
// c, which agrees with the reflection estimate in the limit of many rays.
float DecayRateOf(const CellTotals& t, double voxel_size_m) {
  if (!(t.hits > 0.f)) return 0.f;
  if (!(t.length_m > 0.f)) return 1.f;
  const double lambda = static_cast<double>(t.hits) / static_cast<double>(t.length_m);
  return static_cast<float>(1.0 - std::exp(-lambda * voxel_size_m));
}

float HistogramReflectanceOf(const Histogram4& hist) { return std::clamp(1.f - hist[3], 0.f, 1.f); }  // eq. 7.14

// ch. 6.3: alpha += 1 - p_dyn at the endpoint, beta += p_dyn there and += 1 per traversal.
float StaticReflectanceOf(const CellTotals& t) {
  const float alpha = t.static_weight;
  const float beta = t.misses + (t.hits - t.static_weight);
  return alpha + beta > 0.f ? alpha / (alpha + beta) : 0.f;
}

ReflectanceMethod MethodOf(const MapConfig& config) {
  return config.mode == MapMode::kStaticOnly ? ReflectanceMethod::kStaticReflection : config.reflectance;
}

float ConfiguredReflectanceOf(const CellTotals& t, const Histogram4& hist, const MapConfig& config) {
  switch (MethodOf(config)) {
    case ReflectanceMethod::kReflection: return ReflectionOf(t);
    case ReflectanceMethod::kDecayRate: return DecayRateOf(t, config.voxel_size_m);
    case ReflectanceMethod::kHistogram: return HistogramReflectanceOf(hist);
    case ReflectanceMethod::kStaticReflection: return StaticReflectanceOf(t);
  }
  return 0.f;
}

CellEstimate EstimateFrom(const CellTotals& t, const Histogram4& hist, const MapConfig& config) {
  CellEstimate e;
  e.hits = t.hits;
  e.misses = t.misses;
  e.histogram = hist;
  e.reflectance_reflection = ReflectionOf(t);
  e.reflectance_decay = DecayRateOf(t, config.voxel_size_m);
  e.reflectance_histogram = HistogramReflectanceOf(hist);
  e.reflectance_static = StaticReflectanceOf(t);
  switch (MethodOf(config)) {
    case ReflectanceMethod::kReflection: e.reflectance = e.reflectance_reflection; break;
    case ReflectanceMethod::kDecayRate: e.reflectance = e.reflectance_decay; break;
    case ReflectanceMethod::kHistogram: e.reflectance = e.reflectance_histogram; break;
    case ReflectanceMethod::kStaticReflection: e.reflectance = e.reflectance_static; break;
  }
  e.types = TypesOf(hist);
  e.most_likely = e.types.MostLikely();
  return e;
}

}  // namespace

CellEstimate EstimateRich(const RichCell& c, const MapConfig& config) {
  CellEstimate e = EstimateFrom(c.totals(), c.MeanHistogram(), config);
  e.last_break_scan = c.last_break_scan();
  return e;
}

RichFilterKey FilterKeyOf(const RichCell& c, const MapConfig& config) {
  return {ConfiguredReflectanceOf(c.totals(), c.MeanHistogram(), config), TypesOf(c.MeanHistogram()).MostLikely()};
}

bool RichPassesFilter(const RichCell& c, const MapConfig& config, float min_reflectance,
                      uint8_t type_mask) {
  return KeyPassesFilter(FilterKeyOf(c, config), min_reflectance, type_mask);
}

CellEstimate EstimateCompact(const CompactCell& c, const MapConfig& config) {
  CellTotals t;
  t.misses = c.misses;
  t.length_m = c.length_m;
  return EstimateFrom(t, MissHistogram(config.measurement), config);
}

}  // namespace mapserver::mapping
