// CnnModel on the committed default model (models/dynamics/cnn.onnx + .json): loading, input
// normalisation, probabilities on a real held-out KITTI tracking frame, and errors as values.
#include "server/core/dynamics/cnn_model.h"

#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <array>
#include <filesystem>
#include <functional>
#include <fstream>
#include <nlohmann/json.hpp>

#include "readers/labelled_scans.h"
#include "tests/testdata/testdata.h"
#include "training/cnn/cnn_dataset.h"

namespace mapserver::dynamics {
namespace {

using nlohmann::json;

std::string ModelPath() { return std::string(MAPSERVER_DEFAULT_MODEL_DIR) + "/dynamics/cnn.onnx"; }

// Scan 70 of kitti-tracking-0000 (the first held-out scan) with the motion prior fed by scan 69.
struct HeldOutFrame {
  readers::LabelledScan scan;
  training::CnnSample sample;
};

const HeldOutFrame& Frame() {
  static const HeldOutFrame frame = [] {
    readers::KittiLoadOptions o;
    o.first_scan = 69;
    o.num_scans = 2;
    o.remove_ground = false;
    auto scans = readers::LoadKittiTracking(testdata::DataPath("kitti-tracking-0000"), o);
    EXPECT_TRUE(scans.ok()) << scans.status().ToString();
    HeldOutFrame f;
    if (!scans.ok()) return f;
    const RangeImageConfig config;
    const auto motion = training::MotionPerPointInTimeOrder(*scans, config);
    auto sample = training::BuildCnnSample(scans->back(), motion.back(), Eigen::Vector3d::Zero(), config);
    EXPECT_TRUE(sample.ok()) << sample.status().ToString();
    f.scan = scans->back();
    if (sample.ok()) f.sample = std::move(sample).value();
    return f;
  }();
  return frame;
}

CnnModel LoadCommitted() {
  auto model = CnnModel::Load(ModelPath());
  EXPECT_TRUE(model.ok()) << model.status().ToString();
  return std::move(model).value();
}

TEST(CnnModelTest, CommittedModelLoadsWithItsJson) {
  auto model = CnnModel::Load(ModelPath());
  ASSERT_TRUE(model.ok()) << model.status().ToString();
  const CnnModelInfo& info = model->info();
  EXPECT_EQ(info.num_classes, 3);
  EXPECT_EQ(info.image.height, 64);
  EXPECT_EQ(info.image.width, 2048);
  EXPECT_DOUBLE_EQ(info.image.fov_up_deg, 2.0);
  EXPECT_DOUBLE_EQ(info.image.fov_down_deg, -24.8);
  ASSERT_FALSE(info.channels.empty());
  EXPECT_EQ(info.channels.front(), "range_diff");
  EXPECT_TRUE(info.uses_motion_prior());  // ch. 7.4.2: precompMotion separates moving from movable
  EXPECT_EQ(info.channel_means.size(), info.channels.size());
  EXPECT_EQ(info.channel_scales.size(), info.channels.size());
  EXPECT_EQ(info.channel_clip_max.size(), info.channels.size());
}

TEST(CnnModelTest, BuildInputClampsSubtractsTheMeanAndDividesByTheScale) {
  CnnModel model = LoadCommitted();
  const HeldOutFrame& f = Frame();
  const CnnModelInfo& info = model.info();
  const std::vector<float> input = model.BuildInput(f.sample.image, f.sample.motion_pixels);
  const size_t px = f.sample.image.pixels();
  ASSERT_EQ(input.size(), info.channels.size() * px);
  // A pixel with a large rangeDiff (an object border) and an empty one.
  size_t border = 0, empty = 0;
  for (size_t i = 0; i < px; ++i) {
    if (f.sample.image.range_diff[i] > f.sample.image.range_diff[border]) border = i;
    if (f.sample.image.point_of_pixel[i] < 0) empty = i;
  }
  for (size_t c = 0; c < info.channels.size(); ++c) {
    const std::string& name = info.channels[c];
    const std::vector<float>& plane = name == "range_diff" ? f.sample.image.range_diff
                                      : name == "intensity" ? f.sample.image.intensity
                                      : name == "height"    ? f.sample.image.height_m
                                      : name == "range"     ? f.sample.image.range_m
                                                            : f.sample.motion_pixels;
    for (size_t i : {border, empty, px / 2}) {
      const float expected = (std::min(plane[i], info.channel_clip_max[c]) - info.channel_means[c]) / info.channel_scales[c];
      EXPECT_FLOAT_EQ(input[c * px + i], expected) << name << " pixel " << i;
    }
  }
  // Without motion evidence the motion channel is the normalised zero.
  const auto motion_c = static_cast<size_t>(
      std::find(info.channels.begin(), info.channels.end(), "precomp_motion") - info.channels.begin());
  const std::vector<float> no_motion = model.BuildInput(f.sample.image, {});
  EXPECT_FLOAT_EQ(no_motion[motion_c * px + px / 2], -info.channel_means[motion_c] / info.channel_scales[motion_c]);
}

TEST(CnnModelTest, ProbabilitiesOnARealHeldOutFrameSumToOneAndFollowTheTruth) {
  CnnModel model = LoadCommitted();
  const HeldOutFrame& f = Frame();
  auto p = model.PredictPixels(f.sample.image, f.sample.motion_pixels);
  ASSERT_TRUE(p.ok()) << p.status().ToString();
  const size_t px = f.sample.image.pixels();
  ASSERT_EQ(p->size(), px * 3);
  double max_sum_error = 0.0;
  for (size_t i = 0; i < px; ++i) {
    double sum = 0.0;
    for (size_t k = 0; k < 3; ++k) {
      const float v = (*p)[i * 3 + k];
      ASSERT_TRUE(v >= 0.f && v <= 1.f) << "pixel " << i << " class " << k << ": " << v;
      sum += static_cast<double>(v);
    }
    max_sum_error = std::max(max_sum_error, std::abs(sum - 1.0));
  }
  EXPECT_LT(max_sum_error, 1e-5);
  // The trained model, not noise: labelled pixels mostly right, and each class's probability is
  // higher on its own truth than on static truth.
  size_t labelled = 0, correct = 0;
  std::array<double, 3> p_on_own{}, p_on_static{};
  std::array<size_t, 3> n_own{};
  for (size_t i = 0; i < px; ++i) {
    const uint8_t truth = f.sample.labels[i];
    if (truth == training::kIgnoreLabel) continue;
    ++labelled;
    const float* q = p->data() + i * 3;
    correct += static_cast<size_t>(std::max_element(q, q + 3) - q) == truth;
    p_on_own[truth] += static_cast<double>(q[truth]);
    ++n_own[truth];
    if (truth == 0) {
      for (size_t k = 0; k < 3; ++k) p_on_static[k] += static_cast<double>(q[k]);
    }
  }
  ASSERT_GT(labelled, 10000u);
  EXPECT_GT(static_cast<double>(correct) / static_cast<double>(labelled), 0.85);
  for (size_t k = 1; k < 3; ++k) {
    ASSERT_GT(n_own[k], 100u) << "class " << k << " is in this frame";
    EXPECT_GT(p_on_own[k] / static_cast<double>(n_own[k]), 2.0 * p_on_static[k] / static_cast<double>(n_own[0]))
        << "class " << k;
  }
}

TEST(CnnModelTest, OutputBlockInCppEqualsEveryLayerInOpenCvOnARealFrame) {
  CnnModel fused = LoadCommitted();
  EXPECT_TRUE(fused.fused_output_tail()) << "the committed network ends in cnn_net.py's output block";
  CnnModel::Options whole;
  whole.fuse_output_tail = false;
  auto opencv_only = CnnModel::Load(ModelPath(), whole);
  ASSERT_TRUE(opencv_only.ok()) << opencv_only.status().ToString();
  EXPECT_FALSE(opencv_only->fused_output_tail());
  const HeldOutFrame& f = Frame();
  // Twice each, alternating: the second call of each runs on buffers the other did not touch.
  for (int round = 0; round < 2; ++round) {
    auto a = fused.PredictPixels(f.sample.image, f.sample.motion_pixels);
    auto b = opencv_only->PredictPixels(f.sample.image, f.sample.motion_pixels);
    ASSERT_TRUE(a.ok() && b.ok());
    ASSERT_EQ(a->size(), b->size());
    float max_diff = 0.f;
    size_t argmax_differs = 0;
    for (size_t i = 0; i < a->size(); i += 3) {
      for (size_t k = 0; k < 3; ++k) max_diff = std::max(max_diff, std::abs((*a)[i + k] - (*b)[i + k]));
      argmax_differs += std::max_element(a->begin() + i, a->begin() + i + 3) - (a->begin() + i) !=
                        std::max_element(b->begin() + i, b->begin() + i + 3) - (b->begin() + i);
    }
    EXPECT_LT(max_diff, 1e-5f) << "round " << round;
    EXPECT_LE(argmax_differs, 2u) << "round " << round;
  }
}

TEST(CnnModelTest, WrongImageSizeIsInvalidArgument) {
  CnnModel model = LoadCommitted();
  RangeImage small;
  small.height = 32;
  small.width = 2048;
  for (auto* plane : {&small.range_m, &small.intensity, &small.height_m, &small.range_diff}) plane->assign(small.pixels(), 0.f);
  auto p = model.PredictPixels(small, {});
  ASSERT_FALSE(p.ok());
  EXPECT_EQ(p.status().code(), StatusCode::kInvalidArgument);
  EXPECT_NE(p.status().message().find("64x2048"), std::string::npos) << p.status().message();
}

TEST(CnnModelTest, WrongMotionSizeIsInvalidArgument) {
  CnnModel model = LoadCommitted();
  const HeldOutFrame& f = Frame();
  const std::vector<float> motion(f.sample.image.pixels() - 1, 0.f);
  auto p = model.PredictPixels(f.sample.image, motion);
  ASSERT_FALSE(p.ok());
  EXPECT_EQ(p.status().code(), StatusCode::kInvalidArgument);
  EXPECT_NE(p.status().message().find("motion_pixels"), std::string::npos) << p.status().message();
}

// A copy of the committed model in a temp folder with its json edited by `edit`.
StatusOr<CnnModel> LoadWithEditedJson(const testdata::TempDir& dir, const std::function<void(json&)>& edit) {
  const std::string onnx = dir.File("edited.onnx");
  std::filesystem::copy_file(ModelPath(), onnx, std::filesystem::copy_options::overwrite_existing);
  std::ifstream in(std::filesystem::path(ModelPath()).replace_extension(".json"));
  json j = json::parse(in);
  edit(j);
  std::ofstream(dir.File("edited.json")) << j.dump();
  return CnnModel::Load(onnx);
}

TEST(CnnModelTest, MissingOrBadJsonFieldIsInvalidArgumentNamingIt) {
  const testdata::TempDir dir;
  for (const char* field : {"channels", "channel_means", "num_classes", "image"}) {
    auto model = LoadWithEditedJson(dir, [&](json& j) { j.erase(field); });
    ASSERT_FALSE(model.ok()) << field;
    EXPECT_EQ(model.status().code(), StatusCode::kInvalidArgument) << field;
    EXPECT_NE(model.status().message().find(std::string("'") + field + "'"), std::string::npos) << model.status().message();
  }
  auto no_width = LoadWithEditedJson(dir, [](json& j) { j["image"].erase("width"); });
  ASSERT_FALSE(no_width.ok());
  EXPECT_NE(no_width.status().message().find("'image.width'"), std::string::npos) << no_width.status().message();
  auto short_means = LoadWithEditedJson(dir, [](json& j) { j["channel_means"].erase(0); });
  ASSERT_FALSE(short_means.ok());
  EXPECT_NE(short_means.status().message().find("'channel_means'"), std::string::npos) << short_means.status().message();
  auto bad_scale = LoadWithEditedJson(dir, [](json& j) { j["channel_scales"][0] = 0.0; });
  ASSERT_FALSE(bad_scale.ok());
  EXPECT_NE(bad_scale.status().message().find("'channel_scales'"), std::string::npos) << bad_scale.status().message();
  auto unknown = LoadWithEditedJson(dir, [](json& j) { j["channels"][0] = "colour"; });
  ASSERT_FALSE(unknown.ok());
  EXPECT_NE(unknown.status().message().find("colour"), std::string::npos) << unknown.status().message();
}

TEST(CnnModelTest, JsonThatDoesNotMatchTheNetworkIsRejectedAtLoad) {
  const testdata::TempDir dir;
  // One channel fewer than the network takes.
  auto fewer = LoadWithEditedJson(dir, [](json& j) {
    for (const char* key : {"channels", "channel_means", "channel_scales", "channel_clip_max"}) j[key].erase(j[key].size() - 1);
  });
  ASSERT_FALSE(fewer.ok());
  EXPECT_EQ(fewer.status().code(), StatusCode::kInvalidArgument) << fewer.status().ToString();
  auto classes = LoadWithEditedJson(dir, [](json& j) { j["num_classes"] = 2; });
  ASSERT_FALSE(classes.ok());
  EXPECT_EQ(classes.status().code(), StatusCode::kInvalidArgument) << classes.status().ToString();
}

TEST(CnnModelTest, MissingFilesAreNotFoundAndGarbageOnnxIsInternal) {
  const testdata::TempDir dir;
  auto missing = CnnModel::Load(dir.File("none.onnx"));
  ASSERT_FALSE(missing.ok());
  EXPECT_EQ(missing.status().code(), StatusCode::kNotFound);

  const std::string onnx = dir.File("m.onnx");
  std::filesystem::copy_file(ModelPath(), onnx);
  auto no_json = CnnModel::Load(onnx);
  ASSERT_FALSE(no_json.ok());
  EXPECT_EQ(no_json.status().code(), StatusCode::kNotFound);
  EXPECT_NE(no_json.status().message().find("m.json"), std::string::npos) << no_json.status().message();

  std::filesystem::copy_file(std::filesystem::path(ModelPath()).replace_extension(".json"), dir.File("g.json"));
  ASSERT_TRUE(testdata::WriteFile(dir.File("g.onnx"), "not a protobuf").ok());
  auto garbage = CnnModel::Load(dir.File("g.onnx"));
  ASSERT_FALSE(garbage.ok());
  EXPECT_EQ(garbage.status().code(), StatusCode::kInternal) << garbage.status().ToString();
}

}  // namespace
}  // namespace mapserver::dynamics
