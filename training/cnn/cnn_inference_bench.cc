// cnn_inference_bench: wall time of CnnModel::PredictPixels (input building, OpenCV dnn forward,
// output transposition) on a real 64 x 2048 KITTI scan, with a fixed number of OpenCV threads.
// Prints one JSON line: median / mean / min ms over --repeat runs after one warm-up run.
#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>

#include <algorithm>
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
  readers::KittiLoadOptions k;
  k.first_scan = std::max(0, o.scan - 1);
  k.num_scans = o.scan - k.first_scan + 1;
  k.remove_ground = false;
  auto scans = readers::LoadKittiTracking(o.kitti_tracking_dir, k);
  if (!scans.ok()) return scans.status();
  const std::vector<std::vector<float>> motion = MotionPerPointInTimeOrder(*scans, model->info().image);
  auto sample = BuildCnnSample(scans->back(), motion.back(), Eigen::Vector3d::Zero(), model->info().image);
  if (!sample.ok()) return sample.status();
  std::vector<double> ms;
  for (int i = 0; i <= o.repeat; ++i) {
    const auto t0 = std::chrono::steady_clock::now();
    auto p = model->PredictPixels(sample->image, sample->motion_pixels);
    const auto t1 = std::chrono::steady_clock::now();
    if (!p.ok()) return p.status();
    if (i > 0) ms.push_back(std::chrono::duration<double, std::milli>(t1 - t0).count());
  }
  std::sort(ms.begin(), ms.end());
  const double mean = std::accumulate(ms.begin(), ms.end(), 0.0) / static_cast<double>(ms.size());
  const nlohmann::json out = {{"model", o.model_path}, {"threads", o.threads}, {"repeat", o.repeat},
                              {"height", sample->image.height}, {"width", sample->image.width},
                              {"median_ms", ms[ms.size() / 2]}, {"mean_ms", mean}, {"min_ms", ms.front()}};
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
