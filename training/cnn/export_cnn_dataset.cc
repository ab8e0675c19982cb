// export_cnn_dataset: writes the training images of the range-image CNN (thesis ch. 5.4.2, 7.4.2)
// from a labelled KITTI tracking sequence (default: the shared kitti-tracking-0000) or a
// SemanticKITTI sequence folder. Per image `sNNN_oK.npy` (float32 5 x H x W, kCnnExportChannels)
// and `sNNN_oK_label.npy` (uint8 H x W); K = 0 is the scan as recorded, K >= 1 an origin shift.
// `index.json` lists the images, `channel_stats.json` holds per-channel mean and std over all
// pixels of the exported images, and label counts.
//
// `--beams 32|16`: the images of a 32- or 16-beam sensor, DERIVED from the HDL-64 scans by
// keeping every 2nd / 4th ring (KeepEveryNthRing), one image row per beam; a CNN trained on them
// is a per-sensor model (cnn_<rows>rows.onnx, estimators.h). `--columns N`: images N columns wide
// (default 2048), for a model with a coarser azimuth.
//
// The default split: scans 0..69 train (60..69 used as held-in validation by train_cnn.py),
// 70..99 are the held-out test set.
#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <numbers>
#include <random>

#include "readers/labelled_scans.h"
#include "training/cnn/cnn_dataset.h"
#include "training/cnn/npy_file.h"
#include "training/map_labels/map_labels.h"

namespace mapserver::training {
namespace {

struct ExportOptions {
  std::string kitti_tracking_dir = std::string(MAPSERVER_DEFAULT_DATA_DIR) + "/kitti-tracking-0000";
  std::string semantic_kitti_dir;  // set: read this SemanticKITTI sequence instead
  std::string out_dir;
  int first_scan = 0;
  int num_scans = 70;
  int history_scans = 10;  // scans before first_scan run through the motion prior only
  int origin_shifts = 3;
  double origin_shift_radius_m = 1.0;
  uint32_t seed = 1;
  // Labels derived from the map (derive_map_labels) instead of the data set's ground truth.
  std::string labels_dir;
  // Fewer than 64: scans of a sensor with that many beams DERIVED from the HDL-64 scans
  // (KeepEveryNthRing), projected with one row per beam (a per-sensor model's images).
  int beams = 64;
  // Azimuth columns of the images (the HDL-64's range image: 2048).
  int columns = dynamics::RangeImageConfig{}.width;
};

struct ChannelStats {
  std::vector<double> sum, sum_sq;
  double pixels = 0.0;
  std::array<uint64_t, 4> label_counts{};
  void Add(const std::vector<float>& planes, const std::vector<uint8_t>& labels) {
    const size_t c_count = kCnnExportChannels.size();
    const size_t px = labels.size();
    if (sum.empty()) sum.assign(c_count, 0.0), sum_sq.assign(c_count, 0.0);
    for (size_t c = 0; c < c_count; ++c) {
      double s = 0.0, s2 = 0.0;
      for (size_t i = 0; i < px; ++i) {
        const double v = planes[c * px + i];
        s += v;
        s2 += v * v;
      }
      sum[c] += s;
      sum_sq[c] += s2;
    }
    pixels += static_cast<double>(px);
    for (uint8_t l : labels) ++label_counts[std::min<size_t>(l, 3)];
  }
};

// Loads the scans [first_scan - history, first_scan + num_scans) in time order; *first_exported
// is the position of first_scan in the returned list, *first_index the sequence index of entry 0.
StatusOr<std::vector<readers::LabelledScan>> LoadScans(const ExportOptions& o, size_t* first_exported,
                                                       int* first_index) {
  if (!o.semantic_kitti_dir.empty()) {
    auto all = readers::LoadSemanticKitti(o.semantic_kitti_dir);
    if (!all.ok()) return all.status();
    const int begin = std::max(0, o.first_scan - o.history_scans);
    const int end = std::min<int>(static_cast<int>(all->size()), o.first_scan + o.num_scans);
    if (o.first_scan >= end) return InvalidArgumentError("--first-scan beyond the sequence");
    std::vector<readers::LabelledScan> scans(std::make_move_iterator(all->begin() + begin),
                                             std::make_move_iterator(all->begin() + end));
    *first_exported = static_cast<size_t>(o.first_scan - begin);
    *first_index = begin;
    return scans;
  }
  readers::KittiLoadOptions k;
  k.first_scan = std::max(0, o.first_scan - o.history_scans);
  k.num_scans = o.first_scan + o.num_scans - k.first_scan;
  k.remove_ground = false;
  *first_exported = static_cast<size_t>(o.first_scan - k.first_scan);
  *first_index = k.first_scan;
  return readers::LoadKittiTracking(o.kitti_tracking_dir, k);
}

// Origin shifts of one scan: zero first, then `count` uniform in the horizontal disc.
std::vector<Eigen::Vector3d> OriginShifts(int count, double radius_m, std::mt19937& rng) {
  std::vector<Eigen::Vector3d> shifts = {Eigen::Vector3d::Zero()};
  std::uniform_real_distribution<double> u(0.0, 1.0);
  for (int k = 0; k < count; ++k) {
    const double r = radius_m * std::sqrt(u(rng));
    const double a = 2.0 * std::numbers::pi * u(rng);
    shifts.emplace_back(r * std::cos(a), r * std::sin(a), 0.0);
  }
  return shifts;
}

std::string SampleName(int scan_index, size_t shift) {
  char buf[64];
  std::snprintf(buf, sizeof(buf), "s%03d_o%zu", scan_index, shift);
  return buf;
}

Status WriteJson(const std::string& path, const nlohmann::json& j) {
  std::ofstream f(path);
  f << j.dump(1) << "\n";
  return f ? Status::Ok() : InternalError("cannot write " + path);
}

Status Export(const ExportOptions& o) {
  if (o.num_scans < 1 || o.first_scan < 0 || o.history_scans < 0 || o.origin_shifts < 0 ||
      !(o.origin_shift_radius_m >= 0.0)) {
    return InvalidArgumentError("need --num-scans >= 1, --first-scan/--history-scans/--origin-shifts >= 0");
  }
  const StatusOr<int> rows_per_beam = dynamics::Hdl64RowsPerBeam(o.beams);
  if (!rows_per_beam.ok()) return InvalidArgumentError("--" + rows_per_beam.status().message());
  std::error_code ec;
  std::filesystem::create_directories(o.out_dir, ec);
  if (ec) return InternalError("cannot create " + o.out_dir + ": " + ec.message());
  size_t first_exported = 0;
  int first_index = 0;
  auto scans = LoadScans(o, &first_exported, &first_index);
  if (!scans.ok()) return scans.status();
  if (!o.labels_dir.empty()) MAPSERVER_RETURN_IF_ERROR(ApplyMapLabels(o.labels_dir, *scans));
  dynamics::RangeImageConfig config;
  config.width = o.columns;
  if (Status valid = config.Validate(); !valid.ok()) return InvalidArgumentError("--columns: " + valid.message());
  if (*rows_per_beam > 1) {
    for (readers::LabelledScan& scan : *scans) scan = KeepEveryNthRing(scan, *rows_per_beam, config);
    config.height = o.beams;
  }
  const std::vector<std::vector<float>> motion = MotionPerPointInTimeOrder(*scans, config);

  std::mt19937 rng(o.seed);
  ChannelStats stats;
  nlohmann::json samples = nlohmann::json::array();
  for (size_t s = first_exported; s < scans->size(); ++s) {
    const readers::LabelledScan& scan = (*scans)[s];
    const int scan_index = first_index + static_cast<int>(s);
    const std::vector<Eigen::Vector3d> shifts = OriginShifts(o.origin_shifts, o.origin_shift_radius_m, rng);
    for (size_t k = 0; k < shifts.size(); ++k) {
      auto sample = BuildCnnSample(scan, motion[s], shifts[k], config);
      if (!sample.ok()) return sample.status();
      const std::vector<float> planes = ExportPlanes(*sample);
      const std::string name = SampleName(scan_index, k);
      const auto h = static_cast<size_t>(config.height), w = static_cast<size_t>(config.width);
      MAPSERVER_RETURN_IF_ERROR(WriteNpyFloat32(o.out_dir + "/" + name + ".npy", planes, {kCnnExportChannels.size(), h, w}));
      MAPSERVER_RETURN_IF_ERROR(WriteNpyUint8(o.out_dir + "/" + name + "_label.npy", sample->labels, {h, w}));
      stats.Add(planes, sample->labels);
      samples.push_back({{"scan", scan_index}, {"frame", scan.frame}, {"origin_shift", k},
                         {"origin_shift_sensor_m", {shifts[k].x(), shifts[k].y()}},
                         {"input", name + ".npy"}, {"label", name + "_label.npy"}});
    }
    std::fprintf(stderr, "scan %d (frame %d): %zu images\n", scan_index, scan.frame, shifts.size());
  }
  nlohmann::json channels = nlohmann::json::array();
  for (const char* c : kCnnExportChannels) channels.push_back(c);
  const nlohmann::json image = {{"height", config.height}, {"width", config.width},
                                {"fov_up_deg", config.fov_up_deg}, {"fov_down_deg", config.fov_down_deg}};
  const std::string source = o.semantic_kitti_dir.empty() ? o.kitti_tracking_dir : o.semantic_kitti_dir;
  MAPSERVER_RETURN_IF_ERROR(WriteJson(o.out_dir + "/index.json",
      {{"source", source}, {"first_scan", o.first_scan}, {"num_scans", o.num_scans},
       {"origin_shifts", o.origin_shifts}, {"origin_shift_radius_m", o.origin_shift_radius_m},
       {"seed", o.seed}, {"channels", channels}, {"image", image},
       {"beams", o.beams}, {"beams_derived_from_hdl64", o.beams != 64},
       {"labels", {"static", "movable", "moving", "ignore"}}, {"samples", samples}}));
  nlohmann::json means = nlohmann::json::array(), stds = nlohmann::json::array();
  for (size_t c = 0; c < kCnnExportChannels.size(); ++c) {
    const double mean = stats.sum[c] / stats.pixels;
    means.push_back(mean);
    stds.push_back(std::sqrt(std::max(0.0, stats.sum_sq[c] / stats.pixels - mean * mean)));
  }
  MAPSERVER_RETURN_IF_ERROR(WriteJson(o.out_dir + "/channel_stats.json",
      {{"channels", channels}, {"channel_means", means}, {"channel_stds", stds},
       {"over", "all pixels (empty ones included, as 0) of every exported image"},
       {"label_counts", stats.label_counts}}));
  std::fprintf(stderr, "wrote %zu images to %s\n", samples.size(), o.out_dir.c_str());
  return Status::Ok();
}

}  // namespace
}  // namespace mapserver::training

int main(int argc, char** argv) {
  mapserver::training::ExportOptions o;
  CLI::App app{"Export range-image CNN training data (modalities + per-pixel labels) as .npy"};
  app.add_option("--out", o.out_dir, "output folder (outside the repository)")->required();
  app.add_option("--kitti-tracking", o.kitti_tracking_dir, "kitti-tracking folder")
      ->check(CLI::ExistingDirectory)
      ->capture_default_str();
  app.add_option("--semantic-kitti", o.semantic_kitti_dir, "SemanticKITTI sequence folder (instead of KITTI tracking)")
      ->check(CLI::ExistingDirectory);
  app.add_option("--first-scan", o.first_scan, "first scan exported (index in the sequence)")->capture_default_str();
  app.add_option("--num-scans", o.num_scans, "scans exported")->capture_default_str();
  app.add_option("--history-scans", o.history_scans, "earlier scans fed to the motion prior only")->capture_default_str();
  app.add_option("--origin-shifts", o.origin_shifts, "extra images per scan with a shifted sensor origin")->capture_default_str();
  app.add_option("--origin-shift-radius-m", o.origin_shift_radius_m, "horizontal shift radius")->capture_default_str();
  app.add_option("--labels-dir", o.labels_dir,
                 "labels derive_map_labels wrote there instead of the ground truth (self-supervised)");
  app.add_option("--seed", o.seed, "seed of the origin shifts")->capture_default_str();
  app.add_option("--beams", o.beams,
                 "beams of the sensor the images are for: 64 (the real scans), 32 or 16 (DERIVED by keeping every "
                 "2nd / 4th ring; one image row per beam)")
      ->capture_default_str();
  app.add_option("--columns", o.columns, "azimuth columns of the range images")->capture_default_str();
  CLI11_PARSE(app, argc, argv);
  const mapserver::Status status = mapserver::training::Export(o);
  if (!status.ok()) {
    std::fprintf(stderr, "export_cnn_dataset: %s\n", status.ToString().c_str());
    return 1;
  }
  return 0;
}
