#include "server/core/mapping/break_points.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <numbers>
#include <string>
#include <utility>
#include <vector>

#include "server/core/mapping/break_point_eval.h"

namespace mapserver::mapping {
namespace {

constexpr Histogram4 kStatic90{0.9f, 0.05f, 0.05f, 0.f};
constexpr Histogram4 kMoving96{0.02f, 0.02f, 0.96f, 0.f};  // more confident than kStatic90
constexpr Histogram4 kMoving90{0.05f, 0.05f, 0.9f, 0.f};   // exactly as confident as kStatic90

// A break as seen online: which push reported it, and the stream index it starts at.
struct OnlineBreak {
  uint64_t push = 0;
  uint64_t start = 0;
  bool operator==(const OnlineBreak&) const = default;
};

template <typename Segment>
std::vector<OnlineBreak> RunOnline(Segment& segment, const std::vector<Histogram4>& stream) {
  std::vector<OnlineBreak> out;
  for (size_t t = 0; t < stream.size(); ++t) {
    std::vector<uint64_t> starts;
    const PushResult r = segment.Push(MakeMerged(stream[t]), &starts);
    EXPECT_EQ(r.num_breaks, starts.size());
    if (r.num_breaks > 0) {
      EXPECT_EQ(r.last_break, starts.back());
    }
    for (uint64_t s : starts) out.push_back({t, s});
  }
  return out;
}

std::vector<Histogram4> Repeat(const Histogram4& z, size_t n) { return std::vector<Histogram4>(n, z); }

std::vector<Histogram4> Concat(std::vector<Histogram4> a, const std::vector<Histogram4>& b) {
  a.insert(a.end(), b.begin(), b.end());
  return a;
}

const char* Name(BreakMethod m) {
  switch (m) {
    case BreakMethod::kNone: return "none";
    case BreakMethod::kEntropyMeanOfEntropies: return "entropy_mean_of_entropies";
    case BreakMethod::kEntropyOfMean: return "entropy_of_mean";
    case BreakMethod::kProbabilistic: return "probabilistic";
  }
  return "?";
}

// Online breaks of one stream for the bounded segment at several window sizes and for the
// reference; all must agree, and the common result is returned.
std::vector<OnlineBreak> BreaksAllSegments(const BreakParams& params, const std::vector<Histogram4>& stream) {
  ReferenceSegment reference(params);
  const auto expected = RunOnline(reference, stream);
  for (size_t w : {size_t{1}, size_t{2}, size_t{4}, kDefaultBreakWindow, size_t{64}}) {
    BoundedSegment bounded(params, w);
    EXPECT_EQ(RunOnline(bounded, stream), expected) << Name(params.method) << " W=" << w;
  }
  return expected;
}

void ExpectHistNear(const Histogram4& actual, const std::array<double, 4>& expected, double tol) {
  for (size_t k = 0; k < 4; ++k) {
    EXPECT_NEAR(static_cast<double>(actual[k]), expected[k], tol) << "bin " << k;
  }
}

double Sum(const Histogram4& z) { return static_cast<double>(z[0] + z[1] + z[2] + z[3]); }

// ----------------------------------------------------------------------------------------------
// Entropy and merging

TEST(EntropyTest, UniformIsLn4AndCertainIsZero) {
  EXPECT_NEAR(static_cast<double>(Entropy({0.25f, 0.25f, 0.25f, 0.25f})), std::log(4.0), 1e-6);
  EXPECT_EQ(Entropy({0.f, 0.f, 1.f, 0.f}), 0.f);  // 0 log 0 = 0, no NaN
  EXPECT_NEAR(static_cast<double>(Entropy({0.5f, 0.5f, 0.f, 0.f})), std::log(2.0), 1e-6);
  const MergedMeasurement m = MakeMerged(kStatic90);
  EXPECT_EQ(m.z, kStatic90);
  EXPECT_NEAR(static_cast<double>(m.entropy), -(0.9 * std::log(0.9) + 0.1 * std::log(0.05)), 1e-6);
}

// Two hits (0.7, 0.2, 0.1) and (0.5, 0.3, 0.2) and one miss, ε_h = ε_m = 0.02.
ScanAccumulator TwoHitsOneMiss() {
  ScanAccumulator acc;
  AccumulateHit(acc, {0.7f, 0.2f, 0.1f});
  AccumulateHit(acc, {0.5f, 0.3f, 0.2f});
  AccumulateMiss(acc);
  return acc;
}

TEST(MergeScanTest, MeanByHand) {
  // Hits are (p, 0.02) / 1.02, the miss (0.02, 0.02, 0.02, 1) / 1.06; eq. 7.2 averages the three.
  const Histogram4 z = MergeScan(TwoHitsOneMiss(), MeasurementModel{});
  ExpectHistNear(z,
                 {(0.7 / 1.02 + 0.5 / 1.02 + 0.02 / 1.06) / 3, (0.2 / 1.02 + 0.3 / 1.02 + 0.02 / 1.06) / 3,
                  (0.1 / 1.02 + 0.2 / 1.02 + 0.02 / 1.06) / 3, (0.02 / 1.02 + 0.02 / 1.02 + 1 / 1.06) / 3},
                 1e-6);
  EXPECT_NEAR(Sum(z), 1.0, 1e-6);
}

TEST(MergeScanTest, NormalizedProductByHand) {
  MeasurementModel model;
  model.merge = MergeMethod::kNormalizedProduct;
  // Unnormalised products: 0.7*0.5*0.02, 0.2*0.3*0.02, 0.1*0.2*0.02, 0.02*0.02*1 (the η cancel).
  const double s = 0.007, mv = 0.0012, mg = 0.0004, miss = 0.0004, total = s + mv + mg + miss;
  ExpectHistNear(MergeScan(TwoHitsOneMiss(), model), {s / total, mv / total, mg / total, miss / total}, 1e-6);
}

TEST(MergeScanTest, EpsilonsEnterAsModelled) {
  MeasurementModel model{0.1f, 0.3f, MergeMethod::kMean};
  ScanAccumulator hit;
  AccumulateHit(hit, {1.f, 0.f, 0.f});
  ExpectHistNear(MergeScan(hit, model), {1 / 1.3, 0, 0, 0.3 / 1.3}, 1e-6);
  ScanAccumulator miss;
  AccumulateMiss(miss);
  ExpectHistNear(MergeScan(miss, model), {0.1 / 1.3, 0.1 / 1.3, 0.1 / 1.3, 1 / 1.3}, 1e-6);
  model.merge = MergeMethod::kNormalizedProduct;  // one measurement: product == the measurement
  ExpectHistNear(MergeScan(miss, model), {0.1 / 1.3, 0.1 / 1.3, 0.1 / 1.3, 1 / 1.3}, 1e-6);
}

TEST(MergeScanTest, ProductOfManyMeasurementsDoesNotUnderflow) {
  MeasurementModel product;
  product.merge = MergeMethod::kNormalizedProduct;
  ScanAccumulator misses;
  for (int i = 0; i < 1000; ++i) AccumulateMiss(misses);
  // 0.02^1000 is far below any float: a direct product would be 0/0.
  const Histogram4 z = MergeScan(misses, product);
  for (float v : z) EXPECT_TRUE(std::isfinite(v));
  ExpectHistNear(z, {0, 0, 0, 1}, 1e-7);
  // The mean of identical misses is the single miss.
  ExpectHistNear(MergeScan(misses, MeasurementModel{}), {0.02 / 1.06, 0.02 / 1.06, 0.02 / 1.06, 1 / 1.06}, 1e-6);

  // 2000 hits split evenly between two measurements that only differ by swapping static and
  // movable: the product keeps the tie at 1/2 each although every bin's product, 0.15^1000, is
  // below even the smallest double.
  ScanAccumulator tie;
  for (int i = 0; i < 1000; ++i) {
    AccumulateHit(tie, {0.5f, 0.3f, 0.2f});
    AccumulateHit(tie, {0.3f, 0.5f, 0.2f});
  }
  const Histogram4 t = MergeScan(tie, product);
  ExpectHistNear(t, {0.5, 0.5, 0, 0}, 1e-3);
  EXPECT_NEAR(Sum(t), 1.0, 1e-6);

  // A zero probability is floored before the log, so the sums stay finite.
  ScanAccumulator zero;
  AccumulateHit(zero, {1.f, 0.f, 0.f});
  EXPECT_TRUE(std::isfinite(zero.sum_log_p[1]));
  ExpectHistNear(MergeScan(zero, product), {1 / 1.02, 0, 0, 0.02 / 1.02}, 1e-5);
}

TEST(MergeScanTest, ValidatesModel) {
  EXPECT_TRUE(ValidateMeasurementModel({}).ok());
  EXPECT_EQ(ValidateMeasurementModel({0.f, 0.02f, MergeMethod::kMean}).code(), StatusCode::kInvalidArgument);
  EXPECT_EQ(ValidateMeasurementModel({0.02f, NAN, MergeMethod::kMean}).code(), StatusCode::kInvalidArgument);
  EXPECT_TRUE(ValidateBreakParams({}).ok());
  EXPECT_EQ(ValidateBreakParams({BreakMethod::kProbabilistic, 1.5f}).code(), StatusCode::kInvalidArgument);
  EXPECT_EQ(ValidateBreakParams({BreakMethod::kProbabilistic, NAN}).code(), StatusCode::kInvalidArgument);
}

// ----------------------------------------------------------------------------------------------
// Constructed streams

TEST(BreakPointTest, StaticThenMovingBreaksOnceAtTen) {
  const auto stream = Concat(Repeat(kStatic90, 10), Repeat(kMoving96, 10));
  for (BreakParams params : {BreakParams{BreakMethod::kEntropyMeanOfEntropies}, BreakParams{BreakMethod::kEntropyOfMean},
                             BreakParams{BreakMethod::kProbabilistic, 0.5f}}) {
    // Found online by the very push that appends the first moving measurement.
    EXPECT_EQ(BreaksAllSegments(params, stream), (std::vector<OnlineBreak>{{10, 10}})) << Name(params.method);
  }
  EXPECT_TRUE(BreaksAllSegments({BreakMethod::kNone}, stream).empty());
  // The most different measurements there are give 1 - P_b = 1, which P0 = 1 does not exceed.
  const auto certain = Concat(Repeat({1.f, 0.f, 0.f, 0.f}, 10), Repeat({0.f, 0.f, 1.f, 0.f}, 10));
  EXPECT_TRUE(BreaksAllSegments({BreakMethod::kProbabilistic, 1.f}, certain).empty());
  EXPECT_EQ(BreaksAllSegments({BreakMethod::kProbabilistic, 0.999f}, certain), (std::vector<OnlineBreak>{{10, 10}}));
}

TEST(BreakPointTest, MeanOfEntropiesIsBlindToTypeChangesOfEqualConfidence) {
  // kStatic90 and kMoving90 have the same entropy: eq. 7.6 as printed cannot tell them apart,
  // while the entropy of the mean and the probabilistic method see the change.
  const auto stream = Concat(Repeat(kStatic90, 10), Repeat(kMoving90, 10));
  EXPECT_TRUE(BreaksAllSegments({BreakMethod::kEntropyMeanOfEntropies}, stream).empty());
  const std::vector<OnlineBreak> at_ten{{10, 10}};
  EXPECT_EQ(BreaksAllSegments({BreakMethod::kEntropyOfMean}, stream), at_ten);
  EXPECT_EQ(BreaksAllSegments({BreakMethod::kProbabilistic, 0.5f}, stream), at_ten);
  // Towards a less confident type it breaks never either, however different the types are.
  const auto to_less_confident = Concat(Repeat(kMoving96, 10), Repeat(kStatic90, 10));
  EXPECT_TRUE(BreaksAllSegments({BreakMethod::kEntropyMeanOfEntropies}, to_less_confident).empty());
  EXPECT_EQ(BreaksAllSegments({BreakMethod::kEntropyOfMean}, to_less_confident), at_ten);
}

TEST(BreakPointTest, MeanOfEntropiesBreaksExactlyWhenTheNewEntropyIsBelowTheMean) {
  // Online, eq. 7.6 reduces to: break at the newest measurement iff its entropy is below the
  // segment's mean entropy. Checked against that rule on a mixed stream.
  const std::vector<Histogram4> stream = {kStatic90, {0.6f, 0.2f, 0.2f, 0.f}, {0.4f, 0.3f, 0.3f, 0.f},
                                          {0.7f, 0.2f, 0.1f, 0.f}, {0.1f, 0.1f, 0.8f, 0.f}, kMoving96,
                                          {0.3f, 0.4f, 0.3f, 0.f}, kStatic90};
  std::vector<OnlineBreak> expected;
  double sum = 0;
  size_t count = 0;
  for (size_t t = 0; t < stream.size(); ++t) {
    const double h = static_cast<double>(Entropy(stream[t]));
    if (count > 0 && h < (sum + h) / static_cast<double>(count + 1)) {
      expected.push_back({t, t});
      sum = 0;
      count = 0;
    }
    sum += h;
    ++count;
  }
  ASSERT_GE(expected.size(), 2u);
  EXPECT_EQ(BreaksAllSegments({BreakMethod::kEntropyMeanOfEntropies}, stream), expected);
}

TEST(BreakPointTest, ConstantStreamsDoNotBreak) {
  // 100 equal measurements: more than any window, so the older summary is exercised, and the
  // rounding of sums over different lengths must not count as a change.
  for (const Histogram4& z : {kStatic90, Histogram4{0.4f, 0.3f, 0.3f, 0.f}, Histogram4{0.25f, 0.25f, 0.25f, 0.25f}}) {
    const auto stream = Repeat(z, 100);
    EXPECT_TRUE(BreaksAllSegments({BreakMethod::kEntropyMeanOfEntropies}, stream).empty());
    EXPECT_TRUE(BreaksAllSegments({BreakMethod::kEntropyOfMean}, stream).empty());
    // eq. 7.9 gives P_b = Σ z_k^2 for a constant stream: it does not break while 1 - Σ z_k^2 <= P0.
    const double one_minus_p = 1.0 - static_cast<double>(z[0] * z[0] + z[1] * z[1] + z[2] * z[2] + z[3] * z[3]);
    EXPECT_TRUE(BreaksAllSegments({BreakMethod::kProbabilistic, static_cast<float>(one_minus_p) + 1e-3f}, stream).empty());
  }
}

TEST(BreakPointTest, RoundingIsNoChange) {
  // Two histograms a float ulp apart (as merging different numbers of equal hits can give):
  // their entropies differ by ~1e-7, which must not count as a change for either reading.
  const Histogram4 a = kStatic90;
  const Histogram4 b{std::nextafter(0.9f, 0.f), 0.05f, std::nextafter(0.05f, 1.f), 0.f};
  ASSERT_NE(Entropy(a), Entropy(b));
  std::vector<Histogram4> stream = {b};
  for (int i = 0; i < 30; ++i) stream.push_back(i % 3 == 0 ? b : a);
  EXPECT_TRUE(BreaksAllSegments({BreakMethod::kEntropyMeanOfEntropies}, stream).empty());
  EXPECT_TRUE(BreaksAllSegments({BreakMethod::kEntropyOfMean}, stream).empty());
}

TEST(BreakPointTest, ProbabilisticSplitsUncertainConstantStreams) {
  // The other side of the rule above: P_b is no probability of "same type" for uncertain
  // measurements. (0.4, 0.3, 0.3) has 1 - P_b = 0.66 > 0.5, so every push splits off the newest
  // measurement. P0 has to be learned on data of the kind the map sees (ch. 7.4.3.1).
  const auto breaks = BreaksAllSegments({BreakMethod::kProbabilistic, 0.5f}, Repeat({0.4f, 0.3f, 0.3f, 0.f}, 20));
  ASSERT_EQ(breaks.size(), 19u);
  for (size_t i = 0; i < breaks.size(); ++i) EXPECT_EQ(breaks[i], (OnlineBreak{i + 1, i + 1}));
}

TEST(BreakPointTest, MissOnlyStreamsNeverBreak) {
  // Scans that only pass through a cell, with 1 to 40 rays each.
  std::vector<Histogram4> mean_merged, product_merged;
  MeasurementModel product;
  product.merge = MergeMethod::kNormalizedProduct;
  for (uint32_t i = 0; i < 60; ++i) {
    ScanAccumulator acc;
    for (uint32_t r = 0; r < 1 + (i * 7) % 40; ++r) AccumulateMiss(acc);
    mean_merged.push_back(MergeScan(acc, MeasurementModel{}));
    product_merged.push_back(MergeScan(acc, product));
  }
  for (BreakParams params : {BreakParams{BreakMethod::kEntropyMeanOfEntropies}, BreakParams{BreakMethod::kEntropyOfMean},
                             BreakParams{BreakMethod::kProbabilistic, 0.2f}, BreakParams{BreakMethod::kProbabilistic, 0.5f}}) {
    EXPECT_TRUE(BreaksAllSegments(params, mean_merged).empty()) << Name(params.method);
  }
  EXPECT_TRUE(BreaksAllSegments({BreakMethod::kProbabilistic, 0.2f}, product_merged).empty());
  // With the product, more misses make a more confident miss histogram, and the entropy methods
  // split on that: a known limitation of combining them with kNormalizedProduct.
  EXPECT_FALSE(BreaksAllSegments({BreakMethod::kEntropyOfMean}, product_merged).empty());
}

TEST(FindBreakTest, IndexContract) {
  std::vector<MergedMeasurement> window;
  const BreakParams params{BreakMethod::kProbabilistic, 0.5f};
  EXPECT_FALSE(FindBreak({}, window, params));
  window.push_back(MakeMerged(kMoving96));
  EXPECT_FALSE(FindBreak({}, window, params));  // one measurement, nothing older: no candidate

  // Older part all static, window all moving: the break is at the boundary, index 0.
  OlderSummary older;
  for (int i = 0; i < 20; ++i) older.Add(MakeMerged(kStatic90));
  window.assign(3, MakeMerged(kMoving96));
  for (BreakParams p : {params, BreakParams{BreakMethod::kEntropyOfMean}}) {
    const auto i = FindBreak(older, window, p);
    ASSERT_TRUE(i) << Name(p.method);
    EXPECT_EQ(*i, 0u);
  }
  // Without the older part window[0] cannot start a segment, and the window alone is constant.
  EXPECT_FALSE(FindBreak({}, window, params));
  // One static measurement inside the window: the break is after it, not at it.
  window[0] = MakeMerged(kStatic90);
  EXPECT_EQ(FindBreak({}, window, params), std::optional<size_t>(1));

  // The candidate is reported with 1 - P_b whatever P0; the threshold is strict (eq. 7.9).
  const auto c = FindBreakCandidate({}, window, BreakMethod::kProbabilistic);
  ASSERT_TRUE(c);
  const double p_b = 0.9 * 0.02 + 0.05 * 0.02 + 0.05 * 0.96;
  EXPECT_NEAR(c->value, 1 - p_b, 1e-6);
  EXPECT_TRUE(FindBreak({}, window, {BreakMethod::kProbabilistic, static_cast<float>(c->value) - 1e-4f}));
  EXPECT_FALSE(FindBreak({}, window, {BreakMethod::kProbabilistic, static_cast<float>(c->value) + 1e-4f}));
  // Certain and different measurements: 1 - P_b = 1, which P0 = 1 does not exceed.
  const std::vector<MergedMeasurement> certain = {MakeMerged({1.f, 0.f, 0.f, 0.f}), MakeMerged({0.f, 0.f, 1.f, 0.f})};
  EXPECT_EQ(FindBreakCandidate({}, certain, BreakMethod::kProbabilistic)->value, 1.0);
  EXPECT_FALSE(FindBreak({}, certain, {BreakMethod::kProbabilistic, 1.f}));
  EXPECT_EQ(FindBreak({}, certain, {BreakMethod::kProbabilistic, 0.999f}), std::optional<size_t>(1));
}

TEST(BoundedSegmentTest, Accessors) {
  BoundedSegment segment({BreakMethod::kProbabilistic, 0.5f}, 4);
  EXPECT_EQ(segment.Mean(), (Histogram4{}));
  for (int i = 0; i < 10; ++i) EXPECT_EQ(segment.Push(MakeMerged(kStatic90)).num_breaks, 0u);
  EXPECT_EQ(segment.window().size(), 4u);
  EXPECT_EQ(segment.older().count, 6u);
  EXPECT_EQ(segment.CountSinceBreak(), 10u);
  EXPECT_EQ(segment.LastBreak(), 0u);
  ExpectHistNear(segment.Mean(), {0.9, 0.05, 0.05, 0}, 1e-6);

  const PushResult r = segment.Push(MakeMerged(kMoving96));
  EXPECT_EQ(r.num_breaks, 1u);
  EXPECT_EQ(r.last_break, 10u);
  for (int i = 0; i < 9; ++i) segment.Push(MakeMerged(kMoving96));
  EXPECT_EQ(segment.NumPushed(), 20u);
  EXPECT_EQ(segment.LastBreak(), 10u);
  EXPECT_EQ(segment.CountSinceBreak(), 10u);
  EXPECT_EQ(segment.older().count, 6u);
  ExpectHistNear(segment.Mean(), {0.02, 0.02, 0.96, 0}, 1e-6);
}

TEST(BoundedSegmentTest, P0RangeOfAPush) {
  // Static history, then one moving measurement: the break holds for P0 below 1 - P_b.
  BoundedSegment segment({BreakMethod::kProbabilistic, 0.5f}, 8);
  for (int i = 0; i < 5; ++i) segment.Push(MakeMerged(kStatic90));
  const PushResult r = segment.Push(MakeMerged(kMoving96));
  ASSERT_EQ(r.num_breaks, 1u);
  EXPECT_NEAR(r.p0_valid_hi, 1 - (0.9 * 0.02 + 0.05 * 0.02 + 0.05 * 0.96), 1e-6);
  // The repeated search on the single moving measurement has no candidate: no lower bound.
  EXPECT_EQ(r.p0_valid_lo, -std::numeric_limits<double>::infinity());
  const PushResult same = segment.Push(MakeMerged(kMoving96));
  EXPECT_EQ(same.num_breaks, 0u);
  EXPECT_NEAR(same.p0_valid_lo, 1 - (0.02 * 0.02 * 2 + 0.96 * 0.96), 1e-6);
}

// ----------------------------------------------------------------------------------------------
// Protocol streams (ch. 7.4.3)

// Noisy synthetic pools: argmax equals the label for 80 % of the measurements.
const LabelPools& NoisyPools() {
  static const LabelPools pools = *MakeSyntheticPools(SyntheticPoolOptions{});
  return pools;
}

ProtocolStream NoisyStream(uint64_t seed, size_t n) {
  StreamOptions options;
  options.num_measurements = n;
  options.seed = seed;
  return *MakeProtocolStream(NoisyPools(), options);
}

TEST(ProtocolStreamTest, SyntheticPoolsAreNoisyAsAsked) {
  for (int label = 0; label < kNumLabels; ++label) {
    const auto& pool = NoisyPools()[static_cast<size_t>(label)];
    ASSERT_EQ(pool.size(), 10000u);
    size_t correct = 0;
    for (const Histogram4& z : pool) {
      EXPECT_NEAR(Sum(z), 1.0, 1e-5);
      EXPECT_EQ(z[kMissBin], 0.f);
      const auto argmax = static_cast<int>(std::max_element(z.begin(), z.begin() + 3) - z.begin());
      correct += argmax == label;
    }
    EXPECT_NEAR(static_cast<double>(correct) / 10000.0, 0.8, 0.02);
  }
}

TEST(ProtocolStreamTest, SegmentsLabelsAndDeterminism) {
  // Pools whose entries identify their label: the first bin is label + 1 in tenths.
  LabelPools pools;
  for (int l = 0; l < kNumLabels; ++l) {
    for (int i = 0; i < 7; ++i) {
      const float a = 0.1f * static_cast<float>(l + 1);
      pools[static_cast<size_t>(l)].push_back({a, (1.f - a) * static_cast<float>(i) / 7.f,
                                               (1.f - a) * static_cast<float>(7 - i) / 7.f, 0.f});
    }
  }
  StreamOptions options;
  options.num_measurements = 3000;
  options.seed = 9;
  const ProtocolStream s = *MakeProtocolStream(pools, options);
  ASSERT_EQ(s.measurements.size(), 3000u);
  ASSERT_EQ(s.labels.size(), 3000u);
  std::vector<uint64_t> changes;
  for (size_t t = 0; t < s.labels.size(); ++t) {
    const int l = s.labels[t];
    ASSERT_TRUE(l >= 0 && l < kNumLabels);
    EXPECT_NEAR(static_cast<double>(s.measurements[t].z[0]), 0.1 * (l + 1), 1e-6);
    EXPECT_EQ(s.measurements[t].entropy, Entropy(s.measurements[t].z));
    if (t > 0 && s.labels[t] != s.labels[t - 1]) changes.push_back(t);
  }
  EXPECT_EQ(s.changes, changes);
  uint64_t previous = 0;
  size_t shortest = 1000, longest = 0;
  for (uint64_t c : s.changes) {
    shortest = std::min<size_t>(shortest, c - previous);
    longest = std::max<size_t>(longest, c - previous);
    previous = c;
  }
  EXPECT_EQ(shortest, 5u);  // with ~90 segments both ends of [5, 40] occur
  EXPECT_EQ(longest, 40u);
  EXPECT_LE(s.labels.size() - previous, 40u);

  const ProtocolStream again = *MakeProtocolStream(pools, options);
  EXPECT_EQ(again.labels, s.labels);
  EXPECT_EQ(again.changes, s.changes);
  EXPECT_EQ(*MakeLabelStream(options), s.labels);
  options.seed = 10;
  EXPECT_NE(MakeProtocolStream(pools, options)->labels, s.labels);

  options.min_segment_length = 0;
  EXPECT_EQ(MakeLabelStream(options).status().code(), StatusCode::kInvalidArgument);
  options.min_segment_length = 50;
  EXPECT_EQ(MakeProtocolStream(pools, options).status().code(), StatusCode::kInvalidArgument);
  options.min_segment_length = 5;
  pools[1].clear();
  EXPECT_EQ(MakeProtocolStream(pools, options).status().code(), StatusCode::kInvalidArgument);
}

TEST(ProtocolTest, BoundedEqualsReference) {
  // kDefaultBreakWindow is the smallest window for which the bounded segment predicts exactly
  // the reference's breaks on these four 30k streams. The window must cover the longest
  // detection delay: W = 16 is enough for P0 <= 0.5 and both entropy readings, but not for
  // P0 = 0.7, close to the 1 - P_b (about 0.72) between different types of these pools.
  struct Config {
    BreakMethod method;
    float p0;
  };
  const Config configs[] = {{BreakMethod::kEntropyMeanOfEntropies, 0.f}, {BreakMethod::kEntropyOfMean, 0.f},
                            {BreakMethod::kProbabilistic, 0.3f}, {BreakMethod::kProbabilistic, 0.5f},
                            {BreakMethod::kProbabilistic, 0.7f}};
  bool smaller_window_differs = false;
  for (uint64_t seed = 1; seed <= 4; ++seed) {
    const ProtocolStream stream = NoisyStream(seed, 30000);
    for (const Config& c : configs) {
      ProtocolParams params;
      params.detector = {c.method, c.p0};
      params.use_reference = true;
      const Detections reference = DetectBreaks(stream.measurements, params);
      EXPECT_GT(reference.breaks.size(), 500u);
      params.use_reference = false;
      params.window_capacity = kDefaultBreakWindow;
      const Detections bounded = DetectBreaks(stream.measurements, params);
      EXPECT_EQ(bounded.breaks, reference.breaks) << Name(c.method) << " p0=" << c.p0 << " seed " << seed;
      params.window_capacity = kDefaultBreakWindow - 1;
      smaller_window_differs |= DetectBreaks(stream.measurements, params).breaks != reference.breaks;
      if (c.method == BreakMethod::kProbabilistic && c.p0 <= 0.5f) {
        params.window_capacity = 16;
        EXPECT_EQ(DetectBreaks(stream.measurements, params).breaks, reference.breaks);
      }
    }
  }
  EXPECT_TRUE(smaller_window_differs) << "kDefaultBreakWindow is no longer the smallest agreeing window";
  // A window far too small does lose breaks, so the comparison above can fail.
  ProtocolParams tiny;
  tiny.detector = {BreakMethod::kProbabilistic, 0.7f};
  tiny.window_capacity = 2;
  const ProtocolStream stream = NoisyStream(1, 30000);
  EXPECT_NE(DetectBreaks(stream.measurements, tiny).breaks,
            DetectBreaks(stream.measurements, {tiny.detector, 2, true, 2}).breaks);
}

TEST(ProtocolTest, ResultTableAndScore) {
  // Labels: 0 x5, 1 x5, 2 x5, 0 x5 -> changes 0->1 at 5, 1->2 at 10, 2->0 at 15.
  std::vector<int> labels;
  for (int l : {0, 1, 2, 0}) labels.insert(labels.end(), 5, l);
  const std::vector<uint64_t> truth = {5, 10, 15};

  const ResultTable perfect = MakeResultTable(labels, truth, 2);
  EXPECT_DOUBLE_EQ(Score(perfect), 1.0);
  EXPECT_EQ(perfect.count[0][1], 1u);
  EXPECT_EQ(perfect.count[0][0], 8u);  // 4 + 4 same-label pairs of label 0
  EXPECT_EQ(perfect.count[1][1], 4u);
  EXPECT_EQ(perfect.count[1][0], 0u);
  EXPECT_TRUE(std::isnan(perfect.r[1][0]));  // no change 1 -> 0: left out of the score

  // Nothing predicted: every change missed, no false break. 3 of the 6 counted cells score 1.
  EXPECT_DOUBLE_EQ(Score(MakeResultTable(labels, {}, 2)), 3.0 / 6.0);

  // Within ±τ counts, one prediction detects one change only, the rest are false breaks.
  const std::vector<uint64_t> predicted = {3, 7, 8, 13, 18};
  // 3 and 7 lie within 2 of change 5: 3 is matched (first), 7 is false (label 1 pair).
  // 8: within 2 of 10, matched. 13: 2 away from 15, matched. 18: false (label 0 pair).
  const ResultTable t = MakeResultTable(labels, predicted, 2);
  EXPECT_DOUBLE_EQ(t.r[0][1], 1.0);
  EXPECT_DOUBLE_EQ(t.r[1][2], 1.0);
  EXPECT_DOUBLE_EQ(t.r[2][0], 1.0);
  EXPECT_DOUBLE_EQ(t.r[1][1], 1.0 / 4.0);
  EXPECT_DOUBLE_EQ(t.r[0][0], 1.0 / 8.0);
  EXPECT_DOUBLE_EQ(t.r[2][2], 0.0);
  EXPECT_DOUBLE_EQ(Score(t), (3 + 0.75 + 0.875 + 1) / 6.0);
  // τ = 1: 3 and 13 are too far; 7 is not matched either (2 from 5); 8 and ... none else.
  const ResultTable strict = MakeResultTable(labels, predicted, 1);
  EXPECT_DOUBLE_EQ(strict.r[0][1], 0.0);
  EXPECT_DOUBLE_EQ(strict.r[1][2], 0.0);  // 8 is 2 from 10
  EXPECT_DOUBLE_EQ(strict.r[2][0], 0.0);
  EXPECT_DOUBLE_EQ(strict.r[0][0], 2.0 / 8.0);  // 3 and 18
  EXPECT_DOUBLE_EQ(strict.r[1][1], 2.0 / 4.0);  // 7 and 8
  EXPECT_DOUBLE_EQ(strict.r[2][2], 1.0 / 4.0);  // 13

  // Full 3x3 table with a perfect prediction on a protocol stream.
  const ProtocolStream stream = NoisyStream(3, 5000);
  EXPECT_DOUBLE_EQ(Score(MakeResultTable(stream.labels, stream.changes, 2)), 1.0);
  for (int a = 0; a < kNumLabels; ++a) {
    for (int b = 0; b < kNumLabels; ++b) EXPECT_GT(MakeResultTable(stream.labels, {}, 2).count[a][b], 0u);
  }
}

TEST(ProtocolTest, SeparablePoolsAreDetectedPerfectly) {
  LabelPools one_hot;
  for (size_t l = 0; l < one_hot.size(); ++l) {
    Histogram4 z{};
    z[l] = 1.f;
    one_hot[l].push_back(z);
  }
  StreamOptions options;
  options.num_measurements = 5000;
  const ProtocolStream stream = *MakeProtocolStream(one_hot, options);
  for (bool reference : {false, true}) {
    ProtocolParams params;
    params.use_reference = reference;
    params.tolerance = 0;
    params.detector = {BreakMethod::kProbabilistic, 0.5f};
    EXPECT_EQ(DetectBreaks(stream.measurements, params).breaks, stream.changes);
    params.detector = {BreakMethod::kEntropyOfMean};
    EXPECT_EQ(DetectBreaks(stream.measurements, params).breaks, stream.changes);
    // All entropies are 0: eq. 7.6 as printed never breaks (off-diagonal 0, diagonal 0).
    params.detector = {BreakMethod::kEntropyMeanOfEntropies};
    EXPECT_DOUBLE_EQ(Score(RunProtocol(stream, params)), 3.0 / 9.0);
  }
}

TEST(ProtocolTest, EntropyOfMeanIsTheBetterReading) {
  // Compared with the protocol: the entropy of the mean wins when a detection must be at the
  // change or next to it (τ <= 1). With τ = 2 eq. 7.6 as printed scores higher on noisy pools
  // (0.86 vs 0.80), but only because it breaks at about a third of all positions whatever the
  // types, and a ±2 window catches most changes by chance; its score grows with τ.
  const ProtocolStream stream = NoisyStream(5, 30000);
  ProtocolParams params;
  double previous_printed = 0;
  for (uint64_t tau : {0u, 1u, 2u}) {
    params.tolerance = tau;
    params.detector = {kDefaultEntropyMethod};
    const double of_mean = Score(RunProtocol(stream, params));
    params.detector = {BreakMethod::kEntropyMeanOfEntropies};
    const double printed = Score(RunProtocol(stream, params));
    if (tau <= 1) {
      EXPECT_GT(of_mean, printed + 0.01) << "tau " << tau;
    }
    EXPECT_GT(printed, previous_printed + 0.1);
    previous_printed = printed;
  }
  EXPECT_EQ(kDefaultEntropyMethod, BreakMethod::kEntropyOfMean);
}

TEST(ProtocolTest, ScorerCacheMatchesDirectRuns) {
  const ProtocolStream stream = NoisyStream(6, 5000);
  ProtocolParams params;
  ProbabilisticScorer scorer(stream, params);
  for (int i = 0; i <= 100; i += 4) {
    params.detector = {BreakMethod::kProbabilistic, static_cast<float>(i) / 100.f};
    const double direct = Score(RunProtocol(stream, params));
    EXPECT_EQ(scorer(i / 100.0), direct) << i;
    EXPECT_EQ(scorer(i / 100.0), direct) << i;  // from the cache
  }
  const size_t runs = scorer.num_runs();
  // Other floats in the interval of the run at P0 = 0, which holds up to the smallest accepted
  // 1 - P_b (0.036 on this stream): answered without a run.
  EXPECT_EQ(scorer(1e-9), scorer(0.0));
  EXPECT_EQ(scorer(0.01), scorer(0.0));
  EXPECT_EQ(scorer.num_runs(), runs);
}

TEST(LearnP0Test, FindsTheMaximumOfASmoothFunction) {
  const auto f = [](double p) { return -(p - 0.3) * (p - 0.3); };
  const P0SearchResult r = LearnP0(f, 1, 10);
  EXPECT_NEAR(r.p0, 0.3, 1e-4);
  EXPECT_EQ(r.trace.front().restart, 0);
  EXPECT_EQ(r.trace.back().restart, 9);
  // Each restart ends with 25 iterations without a move.
  EXPECT_GE(r.trace.size(), 10u * 26u);
  const P0SearchResult again = LearnP0(f, 1, 10);
  EXPECT_EQ(again.p0, r.p0);
  EXPECT_EQ(again.trace.size(), r.trace.size());
}

TEST(LearnP0Test, AtLeastAsGoodAsALinearScan) {
  const ProtocolStream stream = NoisyStream(7, 10000);
  ProbabilisticScorer scorer(stream, ProtocolParams{});
  double best_linear = 0;
  for (int i = 0; i <= 100; ++i) best_linear = std::max(best_linear, scorer(i / 100.0));
  const P0SearchResult r = LearnP0([&](double p0) { return scorer(p0); }, 42);
  EXPECT_GE(r.score, best_linear - 0.01);
  EXPECT_GE(r.p0, 0.0);
  EXPECT_LE(r.p0, 1.0);
  EXPECT_EQ(scorer(r.p0), r.score);
  // The score rises from P0 = 0 (a break nearly everywhere) and collapses near P0 = 1.
  EXPECT_GT(r.score, scorer(0.0) + 0.1);
  EXPECT_GT(r.score, scorer(1.0) + 0.1);
}

}  // namespace
}  // namespace mapserver::mapping
