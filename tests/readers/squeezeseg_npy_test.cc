// SqueezeSeg range images (.npy) against the README's counts.
#include <gtest/gtest.h>

#include <array>
#include <cmath>
#include <cstdio>

#include "readers/file_util.h"
#include "readers/squeezeseg_npy.h"
#include "tests/readers/readers_test_util.h"
#include "tests/testdata/testdata.h"

namespace mapserver::readers {
namespace {

std::string Sample(int frame) {
  char name[80];
  std::snprintf(name, sizeof(name), "squeezeseg-kitti-raw/samples/2011_09_26_0001_%010d.npy", frame);
  return testdata::DataPath(name);
}

TEST(SqueezeSegNpyTest, SamplesMatchReadmeCounts) {
  struct Expected {
    int frame;
    size_t car;
    size_t cyclist;
  };
  // README: f10 car 1858; f30 car 1579; f40 car 1328, cyclist 27; f50 car 1027, cyclist 45.
  for (const Expected& e : {Expected{10, 1858, 0}, Expected{30, 1579, 0}, Expected{40, 1328, 27},
                            Expected{50, 1027, 45}}) {
    SCOPED_TRACE("frame " + std::to_string(e.frame));
    StatusOr<SqueezeSegImage> image = ReadSqueezeSegNpy(Sample(e.frame));
    ASSERT_TRUE(image.ok()) << image.status().ToString();
    ASSERT_EQ(image->height, 64);
    ASSERT_EQ(image->width, 512);
    std::array<size_t, 4> labels{};
    size_t valid = 0;
    size_t in_front = 0;
    size_t range_consistent = 0;
    for (int r = 0; r < image->height; ++r) {
      for (int c = 0; c < image->width; ++c) {
        const int label = image->Label(r, c);
        ASSERT_GE(label, 0);
        ASSERT_LE(label, 3);
        ++labels[static_cast<size_t>(label)];
        if (!image->IsValid(r, c)) continue;
        ++valid;
        const float x = image->At(r, c, SqueezeSegChannel::kX);
        const float y = image->At(r, c, SqueezeSegChannel::kY);
        const float z = image->At(r, c, SqueezeSegChannel::kZ);
        in_front += x >= 0.f;
        const float range = image->At(r, c, SqueezeSegChannel::kRange);
        range_consistent += std::abs(std::sqrt(x * x + y * y + z * z) - range) < 0.05f;
      }
    }
    std::printf("frame %d: valid %zu car %zu ped %zu cyclist %zu\n", e.frame, valid, labels[1], labels[2], labels[3]);
    EXPECT_EQ(labels[1], e.car);
    EXPECT_EQ(labels[2], 0u);  // no pedestrians in these frames
    EXPECT_EQ(labels[3], e.cyclist);
    EXPECT_GE(valid, 28200u);  // README: ~28.3k-28.6k valid pixels (f30 has 28277)
    EXPECT_LE(valid, 28650u);
    EXPECT_EQ(in_front, valid);  // front ~90° only
    EXPECT_GT(range_consistent, valid * 99 / 100);  // channel 4 is the range of channels 0-2
  }
}

TEST(SqueezeSegNpyTest, HeaderIsValidated) {
  StatusOr<std::string> bytes = testdata::ReadFile(Sample(10));
  ASSERT_TRUE(bytes.ok());
  ASSERT_TRUE(ParseSqueezeSegNpy(*bytes, "ok.npy").ok());
  const auto with = [&](const std::string& from, const std::string& to) {
    std::string s = *bytes;
    const size_t at = s.find(from);
    EXPECT_NE(at, std::string::npos) << from;
    if (at != std::string::npos) s.replace(at, from.size(), to);
    return ParseSqueezeSegNpy(s, "bad.npy").status();
  };
  EXPECT_TRUE(IsErrorNaming(with("'<f4'", "'>f4'"), StatusCode::kInvalidArgument, "bad.npy", "offset"));
  EXPECT_TRUE(IsErrorNaming(with("'<f4'", "'<f8'"), StatusCode::kInvalidArgument, "bad.npy", "offset"));
  EXPECT_TRUE(IsErrorNaming(with("False", "True "), StatusCode::kInvalidArgument, "bad.npy", "offset"));
  EXPECT_TRUE(IsErrorNaming(with("(64, 512, 6)", "(64, 512, 5)"), StatusCode::kInvalidArgument, "bad.npy", "offset"));
  EXPECT_TRUE(IsErrorNaming(with("(64, 512, 6)", "(64, 512)   "), StatusCode::kInvalidArgument, "bad.npy", "offset"));
  EXPECT_TRUE(IsErrorNaming(with("NUMPY", "NUMPZ"), StatusCode::kInvalidArgument, "bad.npy", "offset 0"));
  // A smaller image of the right layout parses and reads the right values (and trailing bytes
  // are ignored).
  std::string header = "{'descr': '<f4', 'fortran_order': False, 'shape': (1, 2, 6), }";
  header += std::string(128 - 10 - header.size() - 1, ' ') + "\n";  // data 64-byte aligned
  std::string small = std::string("\x93NUMPY\x01\x00", 8);
  AppendLittleEndian(static_cast<uint16_t>(header.size()), &small);
  small += header;
  for (int i = 0; i < 12; ++i) AppendLittleEndian(static_cast<float>(i), &small);
  small += "xx";
  StatusOr<SqueezeSegImage> image = ParseSqueezeSegNpy(small, "small.npy");
  ASSERT_TRUE(image.ok()) << image.status().ToString();
  EXPECT_EQ(image->width, 2);
  EXPECT_EQ(image->At(0, 1, SqueezeSegChannel::kRange), 10.f);
  EXPECT_EQ(image->Label(0, 1), 11);
}

}  // namespace
}  // namespace mapserver::readers
