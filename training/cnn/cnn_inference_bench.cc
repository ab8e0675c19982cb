// cnn_inference_bench: wall time of CnnModel::PredictPixels (input building, OpenCV dnn forward,
// output block, pixel-major probabilities) on a real 64 x 2048 KITTI scan, with a fixed number of
// OpenCV threads. The same model loaded twice, run alternately: as the server runs it (output
// block in C++ where the network has it, `fused`) and with every layer in OpenCV (`opencv_only`).
// Prints one JSON line: median / mean / min ms of each over --repeat runs after one warm-up run,
// the ratio of the medians, and the largest difference between their probabilities.
#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>

#include <algorithm>
#include <cmath>
#include <chrono>
#include <cstdio>
#include <numeric>

#include "readers/labelled_scans.h"
#include "server/core/dynamics/cnn_model.h"
#include "training/cnn/cnn_dataset.h"

namespace mapserver::training {
namespace {

struct BenchOptions {
  std::string model_path = std::string(MAPSERVER_DEFAULT_MODEL_DIR) + "/dynamics/cnn.onnx";
  std::string kitti_tracking_dir = std::string(MAPSERVER_DEFAULT_DATA_DIR) + "/kitti-tracking-0000";
  int scan = 70;
  int repeat = 20;
  int threads = 1;
};

Status Bench(const BenchOptions& o) {
  cv::setNumThreads(o.threads);
  auto model = dynamics::CnnModel::Load(o.model_path);
  if (!model.ok()) return model.status();
  dynamics::CnnModel::Options whole;
  whole.fuse_output_tail = false;
  auto opencv_only = dynamics::CnnModel::Load(o.model_path, whole);
  if (!opencv_only.ok()) return opencv_only.status();
  readers::KittiLoadOptions k;
  k.first_scan = std::max(0, o.scan - 1);
  k.num_scans = o.scan - k.first_scan + 1;
  k.remove_ground = false;
  auto scans = readers::LoadKittiTracking(o.kitti_tracking_dir, k);
  if (!scans.ok()) return scans.status();
  const std::vector<std::vector<float>> motion = MotionPerPointInTimeOrder(*scans, model->info().image);
  auto sample = BuildCnnSample(scans->back(), motion.back(), Eigen::Vector3d::Zero(), model->info().image);
  if (!sample.ok()) return sample.status();
  std::vector<double> ms[2];
  std::vector<float> probabilities[2];
  dynamics::CnnModel* models[2] = {&*model, &*opencv_only};
  for (int i = 0; i <= o.repeat; ++i) {
    for (int m = 0; m < 2; ++m) {
      const auto t0 = std::chrono::steady_clock::now();
      auto p = models[m]->PredictPixels(sample->image, sample->motion_pixels);
      const auto t1 = std::chrono::steady_clock::now();
      if (!p.ok()) return p.status();
      if (i > 0) ms[m].push_back(std::chrono::duration<double, std::milli>(t1 - t0).count());
      probabilities[m] = std::move(p).value();
    }
  }
  float max_diff = 0.f;
  for (size_t i = 0; i < probabilities[0].size(); ++i) {
    max_diff = std::max(max_diff, std::abs(probabilities[0][i] - probabilities[1][i]));
  }
  auto summary = [](std::vector<double>& v) {
    std::sort(v.begin(), v.end());
    const double mean = std::accumulate(v.begin(), v.end(), 0.0) / static_cast<double>(v.size());
    return nlohmann::json{{"median_ms", v[v.size() / 2]}, {"mean_ms", mean}, {"min_ms", v.front()}};
  };
  nlohmann::json fused = summary(ms[0]);
  fused["output_block_in_cpp"] = model->fused_output_tail();
  const nlohmann::json whole_in_opencv = summary(ms[1]);
  const nlohmann::json out = {{"model", o.model_path}, {"threads", o.threads}, {"repeat", o.repeat},
                              {"height", sample->image.height}, {"width", sample->image.width},
                              {"fused", fused}, {"opencv_only", whole_in_opencv},
                              {"speedup_median", whole_in_opencv["median_ms"].get<double>() / fused["median_ms"].get<double>()},
                              {"max_abs_probability_diff", max_diff}};
  std::printf("%s\n", out.dump().c_str());
  return Status::Ok();
}

}  // namespace
}  // namespace mapserver::training

int main(int argc, char** argv) {
  mapserver::training::BenchOptions o;
  CLI::App app{"Time CnnModel::PredictPixels on one real scan"};
  app.add_option("--model", o.model_path, "ONNX model (its .json beside it)")->capture_default_str();
  app.add_option("--kitti-tracking", o.kitti_tracking_dir, "kitti-tracking folder")->capture_default_str();
  app.add_option("--scan", o.scan, "scan index (its predecessor feeds the motion prior)")->capture_default_str();
  app.add_option("--repeat", o.repeat, "timed runs")->check(CLI::PositiveNumber)->capture_default_str();
  app.add_option("--threads", o.threads, "cv::setNumThreads")->check(CLI::PositiveNumber)->capture_default_str();
  CLI11_PARSE(app, argc, argv);
  const mapserver::Status status = mapserver::training::Bench(o);
  if (!status.ok()) {
    std::fprintf(stderr, "cnn_inference_bench: %s\n", status.ToString().c_str());
    return 1;
  }
  return 0;
}
