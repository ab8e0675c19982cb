// The CNN across its two frameworks, on real data:
// - parity: export_cnn_dataset writes a held-out KITTI tracking frame, the committed PyTorch
//   checkpoint (models/dynamics/cnn.pt) gives its probabilities (training/cnn/cnn_torch_predict.py)
//   and CnnModel (OpenCV dnn, models/dynamics/cnn.onnx) must give the same;
// - smoke training: train_cnn.py --smoke on two exported scans writes a model CnnModel loads.
// Needs MAPSERVER_TORCH_PYTHON (a python3 with torch and numpy) and the export tool (bin dir).
#include <gtest/gtest.h>

#include <array>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <nlohmann/json.hpp>

#include "readers/labelled_scans.h"
#include "server/core/dynamics/cnn_model.h"
#include "tests/testdata/testdata.h"
#include "training/cnn/cnn_dataset.h"
#include "training/cnn/npy_file.h"

namespace mapserver::dynamics {
namespace {

std::string BinDir() {
  const char* dir = std::getenv("MAPSERVER_BIN_DIR");
  return dir != nullptr && *dir != '\0' ? dir : MAPSERVER_DEFAULT_BIN_DIR;
}
std::string ModelDir() { return std::string(MAPSERVER_DEFAULT_MODEL_DIR) + "/dynamics"; }
std::string Script(const char* name) { return std::string(MAPSERVER_CNN_TRAINING_DIR) + "/" + name; }
std::string KittiTracking() { return testdata::DataPath("kitti-tracking-0000"); }

// Runs `command` (stderr folded into stdout); returns the exit status and fills *output.
int RunCommand(const std::string& command, std::string* output) {
  int status = 0;
  *output = testdata::RunShellCommand(command + " 2>&1", &status);
  return status;
}

// The scans [first, first + count) of kitti-tracking-0000 with the motion prior over them in time
// order; the sample of the last one, unshifted: what export_cnn_dataset writes for it.
training::CnnSample SampleOfLastScan(int first, int count) {
  readers::KittiLoadOptions o;
  o.first_scan = first;
  o.num_scans = count;
  o.remove_ground = false;
  auto scans = readers::LoadKittiTracking(KittiTracking(), o);
  EXPECT_TRUE(scans.ok()) << scans.status().ToString();
  if (!scans.ok()) return {};
  const RangeImageConfig config;
  const auto motion = training::MotionPerPointInTimeOrder(*scans, config);
  auto sample = training::BuildCnnSample(scans->back(), motion.back(), Eigen::Vector3d::Zero(), config);
  EXPECT_TRUE(sample.ok()) << sample.status().ToString();
  return sample.ok() ? std::move(sample).value() : training::CnnSample{};
}

TEST(CnnParityTest, OpenCvDnnMatchesPyTorchOnAHeldOutFrame) {
  const testdata::TempDir dir;
  std::string out;
  // Scan 70 (held out), its motion prior fed by scans 60..69.
  const std::string export_cmd = BinDir() + "/export_cnn_dataset --kitti-tracking " + KittiTracking() +
                                 " --out " + dir.path() + " --first-scan 70 --num-scans 1 --history-scans 10 --origin-shifts 0";
  ASSERT_EQ(RunCommand(export_cmd, &out), 0) << export_cmd << "\n" << out;
  const std::string predict_cmd = std::string(MAPSERVER_TORCH_PYTHON) + " " + Script("cnn_torch_predict.py") +
                                  " --checkpoint " + ModelDir() + "/cnn.pt --export-dir " + dir.path() +
                                  " --input s070_o0.npy --out " + dir.File("torch.npy");
  ASSERT_EQ(RunCommand(predict_cmd, &out), 0) << predict_cmd << "\n" << out;

  const training::CnnSample sample = SampleOfLastScan(60, 11);
  ASSERT_EQ(sample.image.pixels(), 64u * 2048u);
  // The exported planes are the ones this side builds (same code, same history).
  auto exported = training::ReadNpyFloat32(dir.File("s070_o0.npy"));
  ASSERT_TRUE(exported.ok()) << exported.status().ToString();
  EXPECT_EQ(exported->values, training::ExportPlanes(sample));

  auto model = CnnModel::Load(ModelDir() + "/cnn.onnx");
  ASSERT_TRUE(model.ok()) << model.status().ToString();
  auto opencv = model->PredictPixels(sample.image, sample.motion_pixels);
  ASSERT_TRUE(opencv.ok()) << opencv.status().ToString();
  auto torch = training::ReadNpyFloat32(dir.File("torch.npy"));
  ASSERT_TRUE(torch.ok()) << torch.status().ToString();
  const size_t px = sample.image.pixels();
  ASSERT_EQ(torch->shape, (std::vector<size_t>{3, 64, 2048}));
  double max_diff = 0.0;
  size_t argmax_differs = 0;
  for (size_t i = 0; i < px; ++i) {
    int best_cv = 0, best_torch = 0;
    for (size_t k = 0; k < 3; ++k) {
      const float cv = (*opencv)[i * 3 + k], pt = torch->values[k * px + i];
      max_diff = std::max(max_diff, static_cast<double>(std::abs(cv - pt)));
      if (cv > (*opencv)[i * 3 + static_cast<size_t>(best_cv)]) best_cv = static_cast<int>(k);
      if (pt > torch->values[static_cast<size_t>(best_torch) * px + i]) best_torch = static_cast<int>(k);
    }
    argmax_differs += best_cv != best_torch;
  }
  RecordProperty("max_abs_diff", std::to_string(max_diff));
  std::printf("parity: max |p_opencv - p_torch| = %.3g over %zu pixels x 3 classes\n", max_diff, px);
  EXPECT_LT(max_diff, 1e-4);
  EXPECT_LT(argmax_differs, 20u);
}

TEST(CnnSmokeTrainingTest, SmokeTrainingWritesAModelThatCnnModelRuns) {
  const testdata::TempDir dir;
  std::string out;
  const std::string data = dir.File("data"), model_dir = dir.File("model");
  const std::string export_cmd = BinDir() + "/export_cnn_dataset --kitti-tracking " + KittiTracking() +
                                 " --out " + data + " --first-scan 0 --num-scans 2 --origin-shifts 1";
  ASSERT_EQ(RunCommand(export_cmd, &out), 0) << export_cmd << "\n" << out;
  const std::string train_cmd = std::string(MAPSERVER_TORCH_PYTHON) + " " + Script("train_cnn.py") +
                                " --smoke --threads 1 --data " + data + " --out " + model_dir;
  ASSERT_EQ(RunCommand(train_cmd, &out), 0) << train_cmd << "\n" << out;
  EXPECT_NE(out.find("epoch  1/1"), std::string::npos) << out;

  auto model = CnnModel::Load(model_dir + "/cnn.onnx");
  ASSERT_TRUE(model.ok()) << model.status().ToString();
  EXPECT_EQ(model->info().channels,
            (std::vector<std::string>{"range_diff", "intensity", "height", "precomp_motion"}));
  const training::CnnSample sample = SampleOfLastScan(0, 2);
  auto p = model->PredictPixels(sample.image, sample.motion_pixels);
  ASSERT_TRUE(p.ok()) << p.status().ToString();
  ASSERT_EQ(p->size(), sample.image.pixels() * 3);
  for (size_t i = 0; i < sample.image.pixels(); i += 97) {
    EXPECT_NEAR((*p)[i * 3] + (*p)[i * 3 + 1] + (*p)[i * 3 + 2], 1.0f, 1e-5f) << "pixel " << i;
  }
}

// The per-sensor path: images of a 16-beam sensor DERIVED from the HDL-64 scans, one row per
// beam, train a model of that geometry, which OpenCV runs on a 16-row image.
TEST(CnnSmokeTrainingTest, SixteenBeamImagesTrainASixteenRowModel) {
  const testdata::TempDir dir;
  std::string out;
  const std::string data = dir.File("data16"), model_dir = dir.File("model16");
  const std::string export_cmd = BinDir() + "/export_cnn_dataset --kitti-tracking " + KittiTracking() +
                                 " --out " + data + " --first-scan 0 --num-scans 2 --origin-shifts 0 --beams 16";
  ASSERT_EQ(RunCommand(export_cmd, &out), 0) << export_cmd << "\n" << out;
  std::ifstream index_file(data + "/index.json");
  const nlohmann::json index = nlohmann::json::parse(index_file);
  EXPECT_EQ(index["image"]["height"], 16);
  EXPECT_EQ(index["beams"], 16);
  EXPECT_EQ(index["beams_derived_from_hdl64"], true);
  const std::string train_cmd = std::string(MAPSERVER_TORCH_PYTHON) + " " + Script("train_cnn.py") +
                                " --smoke --threads 1 --data " + data + " --out " + model_dir;
  ASSERT_EQ(RunCommand(train_cmd, &out), 0) << train_cmd << "\n" << out;
  auto model = CnnModel::Load(model_dir + "/cnn.onnx");
  ASSERT_TRUE(model.ok()) << model.status().ToString();
  EXPECT_EQ(model->info().image.height, 16);
  RangeImageConfig image;
  image.height = 16;
  RangeImage empty;
  empty.height = 16;
  empty.width = image.width;
  const size_t pixels = empty.pixels();
  for (std::vector<float>* plane : {&empty.range_m, &empty.intensity, &empty.height_m, &empty.range_diff}) {
    plane->assign(pixels, 0.f);
  }
  auto p = model->PredictPixels(empty, std::vector<float>(pixels, 0.f));
  ASSERT_TRUE(p.ok()) << p.status().ToString();
  EXPECT_EQ(p->size(), pixels * 3);

  const std::string bad_cmd = BinDir() + "/export_cnn_dataset --out " + dir.File("bad") + " --beams 24";
  EXPECT_NE(RunCommand(bad_cmd + " 2>&1", &out), 0);
  EXPECT_NE(out.find("--beams"), std::string::npos) << out;
}

}  // namespace
}  // namespace mapserver::dynamics
