// kitti-tracking-0000 (KITTI raw 2011_09_26_drive_0005): OXTS poses, track classification and
// points in boxes against the README's reference values.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <map>
#include <numbers>

#include "readers/kitti_boxes.h"
#include "readers/kitti_tracking.h"
#include "readers/pcd.h"
#include "tests/readers/readers_test_util.h"
#include "tests/testdata/testdata.h"

namespace mapserver::readers {
namespace {

using testdata::DataPath;

const KittiTrackingSequence& Sequence() {
  static const KittiTrackingSequence* seq = [] {
    StatusOr<KittiTrackingSequence> s = OpenKittiTrackingSequence(DataPath("kitti-tracking-0000"));
    EXPECT_TRUE(s.ok()) << s.status().ToString();
    return s.ok() ? new KittiTrackingSequence(std::move(*s)) : new KittiTrackingSequence();
  }();
  return *seq;
}

TEST(KittiTrackingTest, SequenceLayout) {
  const KittiTrackingSequence& seq = Sequence();
  ASSERT_EQ(seq.scan_frames.size(), 100u);
  EXPECT_EQ(seq.scan_frames.front(), 54);
  EXPECT_EQ(seq.scan_frames.back(), 153);
  EXPECT_EQ(seq.oxts.size(), 154u);
  EXPECT_EQ(seq.T_world_velo.size(), 154u);
  EXPECT_EQ(seq.labels.size(), 1089u);
  size_t lines_54_on = 0;
  std::map<std::string, size_t> per_type;
  for (const KittiObjectLabel& l : seq.labels) {
    if (l.frame < 54) continue;
    ++lines_54_on;
    ++per_type[l.type];
  }
  // README: frames 54-153 hold 841 lines: Car 243, Van 189, Cyclist 100, Pedestrian 16, DontCare 293.
  EXPECT_EQ(lines_54_on, 841u);
  EXPECT_EQ(per_type["Car"], 243u);
  EXPECT_EQ(per_type["Van"], 189u);
  EXPECT_EQ(per_type["Cyclist"], 100u);
  EXPECT_EQ(per_type["Pedestrian"], 16u);
  EXPECT_EQ(per_type["DontCare"], 293u);
  // Frames 54 / 153 at 13:04:37.930 / 13:04:48.150 local: 10.22 s apart.
  EXPECT_NEAR(seq.timestamps_s[153] - seq.timestamps_s[54], 10.22, 0.01);
}

TEST(KittiTrackingTest, PoseOfVeloFrame153InFrame54MatchesReadme) {
  const KittiTrackingSequence& seq = Sequence();
  ASSERT_EQ(seq.T_world_velo.size(), 154u);
  const Transform3d T = seq.T_velo_a_velo_b(54, 153);
  const Eigen::Vector3d t = T.translation();
  std::printf("T_velo54_velo153: t = (%.3f, %.3f, %.3f) m, yaw = %.2f deg, R00 = %.4f, R01 = %.4f\n",
              t.x(), t.y(), t.z(), YawRad(T) * 180.0 / std::numbers::pi, T.linear()(0, 0),
              T.linear()(0, 1));
  EXPECT_NEAR(t.x(), 33.09, 0.05);
  EXPECT_NEAR(t.y(), -29.06, 0.05);
  EXPECT_NEAR(t.z(), 0.04, 0.05);
  // The README's R[0,0] = 0.5508, R[0,1] = 0.8345 is a rotation about z by atan2(-0.8345, 0.5508)
  // = -56.6°, a right turn: yaw = atan2(R[1,0], R[0,0]) with R[1,0] = -R[0,1].
  EXPECT_NEAR(YawRad(T) * 180.0 / std::numbers::pi, -56.6, 0.2);
  EXPECT_NEAR(T.linear()(0, 0), 0.5508, 2e-3);
  EXPECT_NEAR(T.linear()(0, 1), 0.8345, 2e-3);
}

TEST(KittiTrackingTest, TracksAreClassifiedMovingOrParked) {
  const KittiTrackingSequence& seq = Sequence();
  const std::map<int, TrackMotion> tracks =
      ClassifyTracks(seq.labels, seq.calib, seq.T_world_velo, seq.timestamps_s);
  for (const auto& [id, t] : tracks) {
    std::printf("track %2d %-10s frames %3d-%3d speed %.2f m/s max disp %.2f m -> %s\n", id,
                t.type.c_str(), t.first_frame, t.last_frame, t.speed_mps, t.max_displacement_m,
                t.moving ? "moving" : "parked");
  }
  ASSERT_EQ(tracks.size(), 15u);  // tracks 0..14
  for (int id : {0, 1, 4, 12}) {
    ASSERT_TRUE(tracks.count(id)) << id;
    EXPECT_TRUE(tracks.at(id).moving) << "track " << id << " speed " << tracks.at(id).speed_mps;
  }
  for (int id : {3, 5, 6, 7, 8, 9, 10, 11, 13, 14}) {
    ASSERT_TRUE(tracks.count(id)) << id;
    EXPECT_FALSE(tracks.at(id).moving) << "track " << id << " speed " << tracks.at(id).speed_mps;
    EXPECT_LE(tracks.at(id).speed_mps, 0.4) << "track " << id;
  }
  // README speeds: van 0 ~5.9 m/s, cyclist 1 ~4.5 m/s, car 4 ~3 m/s, pedestrian 12 ~1.1 m/s.
  EXPECT_NEAR(tracks.at(0).speed_mps, 5.9, 1.0);
  EXPECT_NEAR(tracks.at(1).speed_mps, 4.5, 1.0);
  EXPECT_NEAR(tracks.at(4).speed_mps, 3.0, 1.0);
  EXPECT_NEAR(tracks.at(12).speed_mps, 1.1, 0.4);
  EXPECT_EQ(tracks.at(3).first_frame, 5);
  EXPECT_EQ(tracks.at(3).last_frame, 114);
  EXPECT_EQ(tracks.at(3).type, "Van");
}

// Counts points per track id in the boxes of `frame`, reading the scan unpacked into `dir`.
std::map<int, size_t> CountPointsPerTrack(const KittiTrackingSequence& seq, int frame,
                                          const std::string& dir, size_t* num_points) {
  char name[40];
  std::snprintf(name, sizeof(name), "pcd/%010d.pcd.xz", frame);
  StatusOr<std::string> pcd = testdata::UnpackXzToDir(DataPath(std::string("kitti-tracking-0000/") + name), dir);
  EXPECT_TRUE(pcd.ok()) << pcd.status().ToString();
  if (!pcd.ok()) return {};
  StatusOr<Scan> scan = ReadKittiTrackingScan(*pcd);
  EXPECT_TRUE(scan.ok()) << scan.status().ToString();
  if (!scan.ok()) return {};
  *num_points = scan->size();
  const std::vector<KittiObjectLabel> labels = LabelsOfFrame(seq.labels, frame);
  const std::vector<int> box = LabelPointsWithBoxes(*scan, labels, seq.calib);
  std::map<int, size_t> per_track;
  for (int b : box) {
    if (b >= 0) ++per_track[labels[static_cast<size_t>(b)].track_id];
  }
  return per_track;
}

void ExpectWithin30Percent(const std::map<int, size_t>& actual, const std::map<int, size_t>& readme,
                           int frame) {
  for (const auto& [track, expected] : readme) {
    const size_t got = actual.count(track) ? actual.at(track) : 0;
    std::printf("frame %d track %d: %zu points in box (README %zu)\n", frame, track, got, expected);
    EXPECT_GE(static_cast<double>(got), 0.7 * static_cast<double>(expected)) << "frame " << frame << " track " << track;
    EXPECT_LE(static_cast<double>(got), 1.3 * static_cast<double>(expected)) << "frame " << frame << " track " << track;
  }
}

TEST(KittiTrackingTest, PointsInBoxesMatchReadmeRegressionValues) {
  const KittiTrackingSequence& seq = Sequence();
  testdata::TempDir tmp;
  size_t n = 0;
  ExpectWithin30Percent(CountPointsPerTrack(seq, 54, tmp.path(), &n), {{0, 619}, {1, 505}, {3, 449}}, 54);
  ExpectWithin30Percent(CountPointsPerTrack(seq, 130, tmp.path(), &n),
                        {{5, 776}, {6, 524}, {7, 250}, {9, 166}}, 130);
  ExpectWithin30Percent(CountPointsPerTrack(seq, 153, tmp.path(), &n),
                        {{8, 1351}, {9, 1992}, {10, 401}, {11, 448}, {12, 471}, {13, 155},
                         {14, 181}, {0, 55}, {1, 203}},
                        153);
}

TEST(KittiTrackingTest, FrameDynamicLabels) {
  const KittiTrackingSequence& seq = Sequence();
  const std::map<int, TrackMotion> tracks =
      ClassifyTracks(seq.labels, seq.calib, seq.T_world_velo, seq.timestamps_s);
  StatusOr<Scan> scan = seq.ReadScan(153);
  ASSERT_TRUE(scan.ok()) << scan.status().ToString();
  EXPECT_NEAR(scan->timestamp_s, seq.timestamps_s[153], 1e-9);
  const std::vector<KittiObjectLabel> labels = LabelsOfFrame(seq.labels, 153);
  const FrameDynamicLabels out = LabelTrackingFrame(*scan, labels, seq.calib, tracks);
  ASSERT_EQ(out.type.size(), scan->size());
  std::map<DynamicType, size_t> per_type;
  size_t ignored = 0;
  size_t in_fov = 0;
  for (size_t i = 0; i < scan->size(); ++i) {
    ++per_type[out.type[i]];
    ignored += out.ignore[i];
    in_fov += out.in_camera_fov[i];
  }
  std::printf("frame 153: static %zu movable %zu moving %zu ignore %zu in fov %zu of %zu\n",
              per_type[DynamicType::kStatic], per_type[DynamicType::kMovable],
              per_type[DynamicType::kMoving], ignored, in_fov, scan->size());
  // Moving: van 0 (~55), cyclist 1 (~203), pedestrian 12 (~471).
  EXPECT_GT(per_type[DynamicType::kMoving], 0.7 * (55 + 203 + 471));
  EXPECT_LT(per_type[DynamicType::kMoving], 1.3 * (55 + 203 + 471));
  // Movable: the parked cars and van 8 (~4700 points together).
  EXPECT_GT(per_type[DynamicType::kMovable], 3000u);
  EXPECT_LT(per_type[DynamicType::kMovable], 7000u);
  EXPECT_GT(ignored, 0u);
  // The front camera sees roughly a quarter of the sweep.
  EXPECT_GT(in_fov, scan->size() / 10);
  EXPECT_LT(in_fov, scan->size() / 2);
  // Labelled boxes lie in the camera view (a few points of boxes cut by the image edge do not).
  size_t in_box = 0;
  size_t in_box_in_fov = 0;
  for (size_t i = 0; i < scan->size(); ++i) {
    if (out.box_index[i] < 0) continue;
    ++in_box;
    in_box_in_fov += out.in_camera_fov[i];
  }
  EXPECT_GT(static_cast<double>(in_box_in_fov), 0.9 * static_cast<double>(in_box));
}

}  // namespace
}  // namespace mapserver::readers
