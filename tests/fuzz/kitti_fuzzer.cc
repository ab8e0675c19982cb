// Fuzz target: the KITTI readers of readers/kitti_*.h and the SemanticKITTI labels. The first
// input byte picks the parser (modulo their number, see kParsers), the rest is the file:
//   0 velodyne .bin            ParseKittiVelodyneBin
//   1 OXTS data line           ParseOxtsLine, then OxtsToPoses
//   2 OXTS timestamps.txt      ReadKittiTimestamps (from a scratch file) and ParseKittiTimestamp
//   3 object / tracking calib  ParseKittiKeyValues and ParseKittiCalib
//   4 object labels            ParseKittiObjectLabels, boxes and point tests on a small scan
//   5 tracking labels          ParseKittiTrackingLabels, LabelsOfFrame, ClassifyTracks
//   6 odometry poses.txt       ParseKittiOdometryPoses
//   7 odometry calib.txt       ParseKittiOdometryCalib
//   8 SemanticKITTI .label     ParseSemanticKittiLabels
// Properties beyond "no crash": errors carry the codes the headers document, and what a
// parser returns has the shape it documents (counts, sizes).
#include <array>
#include <cmath>
#include <string>

#include "readers/kitti_boxes.h"
#include "readers/kitti_calib.h"
#include "readers/kitti_odometry.h"
#include "readers/kitti_oxts.h"
#include "readers/kitti_velodyne.h"
#include "readers/semantic_kitti.h"
#include "tests/fuzz/fuzz_check.h"

namespace mapserver::fuzz {
namespace {

using readers::KittiObjectLabel;

constexpr std::initializer_list<StatusCode> kParseErrors = {StatusCode::kInvalidArgument,
                                                            StatusCode::kDataLoss};

void Velodyne(std::string_view file) {
  StatusOr<Scan> scan = readers::ParseKittiVelodyneBin(file, "fuzz.bin");
  if (!scan.ok()) return RequireDocumentedError(scan.status(), {StatusCode::kDataLoss}, "ParseKittiVelodyneBin");
  Require(scan->size() * readers::kKittiVelodyneRecordBytes == file.size(), "16 bytes a point");
}

void OxtsLine(std::string_view file) {
  StatusOr<readers::OxtsRecord> record = readers::ParseOxtsLine(file, "fuzz.txt");
  if (!record.ok()) return RequireDocumentedError(record.status(), kParseErrors, "ParseOxtsLine");
  const readers::OxtsPoses poses = readers::OxtsToPoses({*record, *record});
  Require(poses.T_world_imu.size() == 2 && poses.T_imu0_imu.size() == 2, "a pose per record");
}

void Timestamps(std::string_view file) {
  // The whole text as one time stamp, as the parser is also called on its own.
  StatusOr<double> single = readers::ParseKittiTimestamp(file, "fuzz.txt", 1, 0);
  if (!single.ok()) RequireDocumentedError(single.status(), {StatusCode::kInvalidArgument}, "ParseKittiTimestamp");
  static const ScratchFile scratch("-timestamps.txt");
  if (!scratch.Write(file)) return;
  StatusOr<std::vector<double>> times = readers::ReadKittiTimestamps(scratch.path());
  if (!times.ok()) return RequireDocumentedError(times.status(), kParseErrors, "ReadKittiTimestamps");
  for (double t : times.value()) Require(std::isfinite(t), "finite time stamps");
}

void Calib(std::string_view file) {
  StatusOr<readers::KittiKeyValues> kv = readers::ParseKittiKeyValues(file, "fuzz.txt");
  if (!kv.ok()) RequireDocumentedError(kv.status(), {StatusCode::kInvalidArgument}, "ParseKittiKeyValues");
  StatusOr<readers::KittiCalib> calib = readers::ParseKittiCalib(file, "fuzz.txt");
  if (!calib.ok()) return RequireDocumentedError(calib.status(), kParseErrors, "ParseKittiCalib");
  (void)calib->T_velo_rect();
}

// A few points around the box locations KITTI labels use, so that the point tests run.
Scan SmallScan() {
  Scan scan;
  for (int i = -4; i <= 4; ++i) {
    scan.points_sensor.push_back({static_cast<float>(2 * i), 1.f, -1.f, 0.5f});
    scan.points_sensor.push_back({10.f, static_cast<float>(i), 0.f, 0.2f});
  }
  return scan;
}

// Identity calibration but for the KITTI axis change velo -> cam0 (x right, y down, z forward).
readers::KittiCalib AxisCalib() {
  readers::KittiCalib calib;
  calib.T_cam0_velo.linear() << 0, -1, 0, 0, 0, -1, 1, 0, 0;
  for (readers::Matrix34d& P : calib.P) P << 700, 0, 600, 0, 0, 700, 180, 0, 0, 0, 1, 0;
  return calib;
}

void ObjectLabels(std::string_view file) {
  StatusOr<std::vector<KittiObjectLabel>> labels = readers::ParseKittiObjectLabels(file, "fuzz.txt");
  if (!labels.ok()) return RequireDocumentedError(labels.status(), kParseErrors, "ParseKittiObjectLabels");
  const Scan scan = SmallScan();
  const std::vector<int> index = readers::LabelPointsWithBoxes(scan, *labels, AxisCalib(), 0.4);
  Require(index.size() == scan.size(), "a box index per point");
  for (int i : index) Require(i >= -1 && i < static_cast<int>(labels->size()), "box index in range");
}

void TrackingLabels(std::string_view file) {
  StatusOr<std::vector<KittiObjectLabel>> labels = readers::ParseKittiTrackingLabels(file, "fuzz.txt");
  if (!labels.ok()) return RequireDocumentedError(labels.status(), kParseErrors, "ParseKittiTrackingLabels");
  size_t in_frames = 0;
  for (int frame = 0; frame < 4; ++frame) in_frames += readers::LabelsOfFrame(*labels, frame).size();
  Require(in_frames <= labels->size(), "frames partition the labels");
  const std::vector<Transform3d> poses(4, Transform3d::Identity());
  const std::map<int, readers::TrackMotion> tracks = readers::ClassifyTracks(*labels, AxisCalib(), poses);
  for (const auto& [id, track] : tracks) Require(track.track_id == id && id >= 0, "tracks keyed by id");
  const Scan scan = SmallScan();
  const readers::FrameDynamicLabels frame_labels =
      readers::LabelTrackingFrame(scan, readers::LabelsOfFrame(*labels, 0), AxisCalib(), tracks, 0.4);
  Require(frame_labels.type.size() == scan.size(), "a type per point");
}

void OdometryPoses(std::string_view file) {
  StatusOr<std::vector<Transform3d>> poses = readers::ParseKittiOdometryPoses(file, "fuzz.txt");
  if (!poses.ok()) return RequireDocumentedError(poses.status(), kParseErrors, "ParseKittiOdometryPoses");
  (void)readers::LidarPosesFromCameraPoses(*poses, Transform3d::Identity());
}

void OdometryCalib(std::string_view file) {
  StatusOr<readers::KittiOdometryCalib> calib = readers::ParseKittiOdometryCalib(file, "fuzz.txt");
  if (!calib.ok()) return RequireDocumentedError(calib.status(), kParseErrors, "ParseKittiOdometryCalib");
}

void SemanticLabels(std::string_view file) {
  StatusOr<std::vector<readers::SemanticLabel>> labels = readers::ParseSemanticKittiLabels(file, "fuzz.label");
  if (!labels.ok()) return RequireDocumentedError(labels.status(), {StatusCode::kDataLoss}, "ParseSemanticKittiLabels");
  Require(labels->size() * 4 == file.size(), "4 bytes a label");
}

constexpr std::array<void (*)(std::string_view), 9> kParsers = {
    Velodyne, OxtsLine, Timestamps, Calib, ObjectLabels, TrackingLabels, OdometryPoses, OdometryCalib,
    SemanticLabels};

}  // namespace
}  // namespace mapserver::fuzz

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  using namespace mapserver::fuzz;
  if (size == 0) return 0;
  kParsers[data[0] % kParsers.size()](AsBytes(data + 1, size - 1));
  return 0;
}
