#include "server/core/dynamics/cnn_model.h"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <limits>
#include <optional>
#include <string>
#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>
#include <opencv2/dnn.hpp>
#include <opencv2/dnn/all_layers.hpp>

#include "server/core/dynamics/cnn_output_tail.h"

namespace mapserver::dynamics {
namespace {

using nlohmann::json;

constexpr const char* kKnownChannels[] = {"range_diff", "intensity", "height", "range", "precomp_motion"};

bool IsKnownChannel(const std::string& name) {
  return std::find(std::begin(kKnownChannels), std::end(kKnownChannels), name) != std::end(kKnownChannels);
}

Status FieldError(const std::string& json_path, const std::string& field, const std::string& what) {
  return InvalidArgumentError("cnn model " + json_path + ": field '" + field + "' " + what);
}

StatusOr<std::vector<float>> ReadFloatArray(const json& j, const std::string& field, size_t expected_size,
                                            const std::string& json_path) {
  if (!j.contains(field)) return FieldError(json_path, field, "is missing");
  const json& a = j[field];
  if (!a.is_array() || a.size() != expected_size) {
    return FieldError(json_path, field, "must be an array of " + std::to_string(expected_size) + " numbers (one per channel)");
  }
  std::vector<float> out;
  for (const json& v : a) {
    if (!v.is_number() || !std::isfinite(v.get<double>())) return FieldError(json_path, field, "must hold finite numbers");
    out.push_back(v.get<float>());
  }
  return out;
}

StatusOr<RangeImageConfig> ReadImageConfig(const json& j, const std::string& json_path) {
  if (!j.contains("image") || !j["image"].is_object()) return FieldError(json_path, "image", "is missing (object expected)");
  const json& im = j["image"];
  RangeImageConfig c;
  for (const char* key : {"height", "width"}) {
    if (!im.contains(key) || !im[key].is_number_integer()) return FieldError(json_path, std::string("image.") + key, "is missing (integer expected)");
  }
  for (const char* key : {"fov_up_deg", "fov_down_deg"}) {
    if (!im.contains(key) || !im[key].is_number()) return FieldError(json_path, std::string("image.") + key, "is missing (number expected)");
  }
  c.height = im["height"].get<int>();
  c.width = im["width"].get<int>();
  c.fov_up_deg = im["fov_up_deg"].get<double>();
  c.fov_down_deg = im["fov_down_deg"].get<double>();
  const Status valid = c.Validate();
  if (!valid.ok()) return FieldError(json_path, "image", "is invalid: " + valid.message());
  return c;
}

// The json beside the onnx file: channels, channel_means, channel_scales (optional),
// channel_clip_max (optional), num_classes, image {height, width, fov_up_deg, fov_down_deg}.
StatusOr<CnnModelInfo> ParseInfo(const std::string& text, const std::string& json_path) {
  const json j = json::parse(text, nullptr, false);
  if (j.is_discarded() || !j.is_object()) return InvalidArgumentError("cnn model " + json_path + ": not a JSON object");
  CnnModelInfo info;
  if (!j.contains("channels") || !j["channels"].is_array() || j["channels"].empty()) {
    return FieldError(json_path, "channels", "is missing (non-empty array of channel names expected)");
  }
  for (const json& c : j["channels"]) {
    if (!c.is_string() || !IsKnownChannel(c.get<std::string>())) {
      return FieldError(json_path, "channels", "holds an unknown channel " + c.dump() +
                                                   " (range_diff, intensity, height, range, precomp_motion)");
    }
    info.channels.push_back(c.get<std::string>());
  }
  auto means = ReadFloatArray(j, "channel_means", info.channels.size(), json_path);
  if (!means.ok()) return means.status();
  info.channel_means = *means;
  if (j.contains("channel_scales")) {
    auto scales = ReadFloatArray(j, "channel_scales", info.channels.size(), json_path);
    if (!scales.ok()) return scales.status();
    if (std::any_of(scales->begin(), scales->end(), [](float s) { return !(s > 0.f); })) {
      return FieldError(json_path, "channel_scales", "must be positive");
    }
    info.channel_scales = *scales;
  } else {
    info.channel_scales.assign(info.channels.size(), 1.f);
  }
  info.channel_clip_max.assign(info.channels.size(), std::numeric_limits<float>::infinity());
  if (j.contains("channel_clip_max") && !j["channel_clip_max"].is_null()) {
    const json& clips = j["channel_clip_max"];
    if (!clips.is_array() || clips.size() != info.channels.size()) {
      return FieldError(json_path, "channel_clip_max", "must be an array with one number or null per channel");
    }
    for (size_t c = 0; c < clips.size(); ++c) {
      if (clips[c].is_null()) continue;
      if (!clips[c].is_number() || !std::isfinite(clips[c].get<double>())) {
        return FieldError(json_path, "channel_clip_max", "must hold finite numbers or null");
      }
      info.channel_clip_max[c] = clips[c].get<float>();
    }
  }
  if (!j.contains("num_classes") || !j["num_classes"].is_number_integer()) {
    return FieldError(json_path, "num_classes", "is missing (integer expected)");
  }
  info.num_classes = j["num_classes"].get<int>();
  if (info.num_classes < 2 || info.num_classes > 16) return FieldError(json_path, "num_classes", "must be 2..16");
  auto image = ReadImageConfig(j, json_path);
  if (!image.ok()) return image.status();
  info.image = *image;
  return info;
}

StatusOr<std::string> ReadText(const std::string& path) {
  std::ifstream f(path, std::ios::binary | std::ios::ate);
  if (!f) return NotFoundError("cnn model: cannot open " + path);
  std::string text(static_cast<size_t>(f.tellg()), '\0');
  f.seekg(0);
  f.read(text.data(), static_cast<std::streamsize>(text.size()));
  if (!f) return InternalError("cnn model: cannot read " + path);
  return text;
}

// The network's output block (cnn_output_tail.h) found in the graph: its weights and the names of
// the two layers whose outputs feed it.
struct TailInGraph {
  OutputTailLayers layers;
  std::string y_layer;     // input of the transposed convolution
  std::string skip_layer;  // second input of the concatenation
};

std::vector<float> BlobValues(const cv::Mat& blob) {
  const cv::Mat flat = blob.isContinuous() ? blob : blob.clone();
  const auto* p = flat.ptr<float>();
  return {p, p + flat.total()};
}

bool IsPlainConv(const cv::Ptr<cv::dnn::Layer>& layer, const char* type, size_t kernel, size_t stride) {
  if (layer->type != type || layer->blobs.empty() || layer->blobs[0].dims != 4 || layer->blobs[0].type() != CV_32F) return false;
  auto conv = layer.dynamicCast<cv::dnn::BaseConvolutionLayer>();
  if (!conv || conv->kernel_size.size() != 2 || conv->strides.size() != 2) return false;
  for (size_t d = 0; d < 2; ++d) {
    if (conv->kernel_size[d] != kernel || conv->strides[d] != stride || conv->dilations[d] != 1 || conv->pads_begin[d] != 0 ||
        conv->pads_end[d] != 0) {
      return false;
    }
  }
  for (size_t adjust : conv->adjust_pads) {
    if (adjust != 0) return false;
  }
  return true;
}

std::vector<float> BiasOrZeros(const cv::Ptr<cv::dnn::Layer>& layer, int channels) {
  if (layer->blobs.size() >= 2 && layer->blobs[1].total() == static_cast<size_t>(channels)) return BlobValues(layer->blobs[1]);
  return std::vector<float>(static_cast<size_t>(channels), 0.f);
}

// Walks back from the network's last layer: [Identity | Permute]* with one Softmax, the 1x1 head
// conv, ReLU, the 1x1 fuse conv, a two-input Concat whose first input is a 2x2 stride-2
// transposed conv. Shapes are checked here; that the semantics match (concat and softmax over
// channels, input order) is checked numerically by the caller.
std::optional<TailInGraph> FindOutputTail(cv::dnn::Net& net) {
  const std::vector<cv::String> names = net.getLayerNames();
  if (names.empty()) return std::nullopt;
  auto single_input = [&](int id) -> int {
    const auto inputs = net.getLayerInputs(id);
    return inputs.size() == 1 ? net.getLayerId(inputs[0]->name) : -1;
  };
  int id = net.getLayerId(names.back());
  int softmaxes = 0;
  while (id > 0) {
    const std::string type = net.getLayer(id)->type;
    if (type != "Identity" && type != "Permute" && type != "Softmax") break;
    softmaxes += type == "Softmax";
    id = single_input(id);
  }
  if (id <= 0 || softmaxes != 1) return std::nullopt;
  const cv::Ptr<cv::dnn::Layer> head = net.getLayer(id);
  if (!IsPlainConv(head, "Convolution", 1, 1)) return std::nullopt;
  const int relu_id = single_input(id);
  if (relu_id <= 0) return std::nullopt;
  auto relu = net.getLayer(relu_id).dynamicCast<cv::dnn::ReLULayer>();
  if (!relu || relu->type != "ReLU" || relu->negativeSlope != 0.f) return std::nullopt;
  const int fuse_id = single_input(relu_id);
  if (fuse_id <= 0) return std::nullopt;
  const cv::Ptr<cv::dnn::Layer> fuse = net.getLayer(fuse_id);
  if (!IsPlainConv(fuse, "Convolution", 1, 1)) return std::nullopt;
  const int concat_id = single_input(fuse_id);
  if (concat_id <= 0 || net.getLayer(concat_id)->type != "Concat") return std::nullopt;
  const auto concat_inputs = net.getLayerInputs(concat_id);
  if (concat_inputs.size() != 2 || !IsPlainConv(concat_inputs[0], "Deconvolution", 2, 2)) return std::nullopt;
  const cv::Ptr<cv::dnn::Layer> up = concat_inputs[0];
  const auto up_inputs = net.getLayerInputs(net.getLayerId(up->name));
  if (up_inputs.size() != 1) return std::nullopt;

  TailInGraph t;
  OutputTailLayers& l = t.layers;
  const cv::Mat& up_w = up->blobs[0];      // Cy x Ct x 2 x 2
  const cv::Mat& fuse_w = fuse->blobs[0];  // Cf x (Ct + Cs) x 1 x 1
  const cv::Mat& head_w = head->blobs[0];  // K x Cf x 1 x 1
  l.y_channels = up_w.size[0];
  l.up_channels = up_w.size[1];
  l.fuse_channels = fuse_w.size[0];
  l.skip_channels = fuse_w.size[1] - l.up_channels;
  l.classes = head_w.size[0];
  if (l.skip_channels <= 0 || head_w.size[1] != l.fuse_channels) return std::nullopt;
  l.up_weights = BlobValues(up_w);
  l.up_bias = BiasOrZeros(up, l.up_channels);
  l.fuse_weights = BlobValues(fuse_w);
  l.fuse_bias = BiasOrZeros(fuse, l.fuse_channels);
  l.head_weights = BlobValues(head_w);
  l.head_bias = BiasOrZeros(head, l.classes);
  t.y_layer = up_inputs[0]->name;
  t.skip_layer = concat_inputs[1]->name;
  return t;
}

}  // namespace

bool CnnModelInfo::uses_motion_prior() const {
  return std::find(channels.begin(), channels.end(), "precomp_motion") != channels.end();
}

struct CnnModel::Impl {
  CnnModelInfo info;
  cv::dnn::Net net;
  std::vector<float> input;  // reused between calls
  // Set when the output block runs in C++: OpenCV then stops at these two layers (y, skip).
  std::optional<OutputTail> tail;
  std::vector<cv::String> tail_inputs;

  // The probabilities of `blob` (1 x channels x the model's image size), pixel-major, from every
  // layer in OpenCV or from OpenCV's trunk and the C++ tail.
  Status Forward(const cv::Mat& blob, std::vector<float>& pixel_major);
  // Uses `found` for inference when it gives the whole network's probabilities on a random input
  // (max abs difference 1e-4); otherwise every layer keeps running in OpenCV.
  void AdoptOutputTailIfEqual(TailInGraph found);
};

Status CnnModel::Impl::Forward(const cv::Mat& blob, std::vector<float>& pixel_major) {
  const int height = info.image.height;
  const int width = info.image.width;
  const auto classes = static_cast<size_t>(info.num_classes);
  const size_t pixels = static_cast<size_t>(height) * width;
  pixel_major.resize(pixels * classes);
  try {
    net.setInput(blob);
    if (tail) {
      // The vector-of-vectors overload hands out OpenCV's own blobs; the flat one copies them.
      std::vector<std::vector<cv::Mat>> outs;
      net.forward(outs, tail_inputs);
      if (outs.size() != 2 || outs[0].empty() || outs[1].empty()) return InternalError("cnn model: the output block's inputs are missing");
      const cv::Mat& y = outs[0][0];
      const cv::Mat& skip = outs[1][0];
      if (y.dims != 4 || y.size[1] != tail->y_channels() || y.size[2] * 2 != height || y.size[3] * 2 != width ||
          !y.isContinuous() || y.type() != CV_32F || skip.dims != 4 || skip.size[1] != tail->skip_channels() || skip.size[2] != height ||
          skip.size[3] != width || !skip.isContinuous() || skip.type() != CV_32F) {
        return InternalError("cnn model: the output block's inputs do not have the shapes it needs");
      }
      return tail->Apply(y.ptr<float>(), skip.ptr<float>(), height, width, pixel_major);
    }
    const cv::Mat out = net.forward();
    if (out.dims != 4 || out.size[0] != 1 || out.size[1] != info.num_classes || out.size[2] != height ||
        out.size[3] != width || out.type() != CV_32F || !out.isContinuous()) {
      return InternalError("cnn model: network output is not 1 x num_classes x H x W float");
    }
    const auto* scores = out.ptr<float>();
    // Class-major (C x H x W) -> pixel-major.
    for (size_t k = 0; k < classes; ++k) {
      const float* plane = scores + k * pixels;
      for (size_t i = 0; i < pixels; ++i) pixel_major[i * classes + k] = plane[i];
    }
  } catch (const cv::Exception& e) {
    return InternalError(std::string("cnn model: inference failed: ") + e.what());
  }
  return Status::Ok();
}

CnnModel::CnnModel(std::unique_ptr<Impl> impl) : impl_(std::move(impl)) {}
CnnModel::~CnnModel() = default;
CnnModel::CnnModel(CnnModel&&) noexcept = default;
CnnModel& CnnModel::operator=(CnnModel&&) noexcept = default;

const CnnModelInfo& CnnModel::info() const { return impl_->info; }
bool CnnModel::fused_output_tail() const { return impl_->tail.has_value(); }

void CnnModel::Impl::AdoptOutputTailIfEqual(TailInGraph found) {
  auto folded = OutputTail::Fold(found.layers);
  if (!folded.ok() || folded->classes() != info.num_classes) return;
  const int sizes[] = {1, static_cast<int>(info.channels.size()), info.image.height, info.image.width};
  cv::Mat blob(4, sizes, CV_32F);
  cv::RNG rng(20261218);
  rng.fill(blob, cv::RNG::NORMAL, 0.0, 1.0);
  std::vector<float> whole, fused;
  if (!Forward(blob, whole).ok()) return;
  tail = std::move(folded).value();
  tail_inputs = {found.y_layer, found.skip_layer};
  float max_diff = 0.f;
  const bool ran = Forward(blob, fused).ok();
  for (size_t i = 0; ran && i < whole.size(); ++i) max_diff = std::max(max_diff, std::fabs(whole[i] - fused[i]));
  if (!ran || !(max_diff <= 1e-4f)) {
    tail.reset();
    tail_inputs.clear();
  }
}

StatusOr<CnnModel> CnnModel::Load(const std::string& onnx_path, const Options& options) {
  std::error_code ec;
  if (!std::filesystem::is_regular_file(onnx_path, ec)) return NotFoundError("cnn model: no file " + onnx_path);
  const std::string json_path = std::filesystem::path(onnx_path).replace_extension(".json").string();
  auto text = ReadText(json_path);
  if (!text.ok()) return text.status();
  auto info = ParseInfo(*text, json_path);
  if (!info.ok()) return info.status();

  auto impl = std::make_unique<Impl>();
  impl->info = std::move(info).value();
  try {
    impl->net = cv::dnn::readNetFromONNX(onnx_path);
    impl->net.setPreferableBackend(cv::dnn::DNN_BACKEND_OPENCV);
    impl->net.setPreferableTarget(cv::dnn::DNN_TARGET_CPU);
  } catch (const cv::Exception& e) {
    return InternalError("cnn model: OpenCV rejects " + onnx_path + ": " + e.what());
  }
  if (impl->net.empty()) return InternalError("cnn model: OpenCV read an empty network from " + onnx_path);
  if (options.fuse_output_tail) {
    std::optional<TailInGraph> found;
    try {
      found = FindOutputTail(impl->net);
    } catch (const cv::Exception&) {
      // a graph OpenCV cannot describe runs as it is (found stays empty)
    }
    if (found) impl->AdoptOutputTailIfEqual(std::move(found).value());
  }
  CnnModel model(std::move(impl));
  // One inference on an all-empty image: the network must take the json's channels and image
  // size and give num_classes outputs per pixel, or the json does not belong to it.
  RangeImage empty;
  empty.height = model.info().image.height;
  empty.width = model.info().image.width;
  for (std::vector<float>* plane : {&empty.range_m, &empty.intensity, &empty.height_m, &empty.range_diff}) {
    plane->assign(empty.pixels(), 0.f);
  }
  auto probe = model.PredictPixels(empty, {});
  if (!probe.ok()) return InvalidArgumentError("cnn model " + onnx_path + " does not match " + json_path + ": " + probe.status().message());
  return model;
}

std::vector<float> CnnModel::BuildInput(const RangeImage& image, std::span<const float> motion_pixels) const {
  const CnnModelInfo& info = impl_->info;
  const size_t pixels = image.pixels();
  std::vector<float> input(info.channels.size() * pixels, 0.f);
  for (size_t c = 0; c < info.channels.size(); ++c) {
    const std::string& name = info.channels[c];
    std::span<const float> plane;
    if (name == "range_diff") plane = image.range_diff;
    else if (name == "intensity") plane = image.intensity;
    else if (name == "height") plane = image.height_m;
    else if (name == "range") plane = image.range_m;
    else if (name == "precomp_motion") plane = motion_pixels;
    const float clip = info.channel_clip_max[c];
    const float mean = info.channel_means[c];
    const float scale = info.channel_scales[c];
    float* out = input.data() + c * pixels;
    // A missing plane (no motion evidence) is all zeros before normalisation.
    for (size_t i = 0; i < pixels; ++i) {
      const float v = std::min(i < plane.size() ? plane[i] : 0.f, clip);
      out[i] = (v - mean) / scale;  // division, as numpy does: bit-equal inputs in the parity test
    }
  }
  return input;
}

StatusOr<std::vector<float>> CnnModel::PredictPixels(const RangeImage& image, std::span<const float> motion_pixels) {
  const CnnModelInfo& info = impl_->info;
  if (image.height != info.image.height || image.width != info.image.width) {
    return InvalidArgumentError("cnn model: image is " + std::to_string(image.height) + "x" + std::to_string(image.width) +
                                ", the model expects " + std::to_string(info.image.height) + "x" + std::to_string(info.image.width));
  }
  const size_t pixels = image.pixels();
  for (const auto* plane : {&image.range_m, &image.intensity, &image.height_m, &image.range_diff}) {
    if (plane->size() != pixels) return InvalidArgumentError("cnn model: image modality planes must have one value per pixel");
  }
  if (!motion_pixels.empty() && motion_pixels.size() != pixels) {
    return InvalidArgumentError("cnn model: motion_pixels has " + std::to_string(motion_pixels.size()) +
                                " values, expected " + std::to_string(pixels) + " (one per pixel) or none");
  }
  impl_->input = BuildInput(image, motion_pixels);
  const int sizes[] = {1, static_cast<int>(info.channels.size()), image.height, image.width};
  const cv::Mat blob(4, sizes, CV_32F, impl_->input.data());
  std::vector<float> probabilities;
  MAPSERVER_RETURN_IF_ERROR(impl_->Forward(blob, probabilities));
  return probabilities;
}

}  // namespace mapserver::dynamics
