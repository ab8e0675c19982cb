// KITTI 3D box labels (object benchmark `label_2/NNNNNN.txt`, tracking benchmark
// `label_02/SSSS.txt`), points-in-box labelling, camera field of view, and moving / parked
// classification of tracks.
//
// Frames: boxes live in `rect` (rectified cam0: x right, y down, z forward [m]) with the origin at
// the bottom centre of the box; points in `velo`. X_velo = inv(Tr_velo_to_cam)·inv(R0_rect)·X_rect.
// Thread-safety: plain value types and free functions.
#pragma once

#include <Eigen/Core>
#include <array>
#include <cstdint>
#include <map>
#include <string>
#include <string_view>
#include <vector>

#include "readers/kitti_calib.h"
#include "common/dynamic_probabilities.h"
#include "common/pose.h"
#include "common/scan.h"
#include "common/status.h"

namespace mapserver::readers {

// One label line.
struct KittiObjectLabel {
  int frame = -1;     // tracking labels only (object labels: -1)
  int track_id = -1;  // tracking labels only; -1 for DontCare (object labels: -1)
  std::string type;   // Car, Van, Truck, Pedestrian, Person_sitting, Cyclist, Tram, Misc, DontCare
  double truncated = 0.0;  // 0..1 (tracking: 0, 1, 2)
  int occluded = 0;        // 0 visible .. 3 unknown
  double alpha_rad = 0.0;  // observation angle
  std::array<double, 4> bbox_px{};  // 2D box in image 2: left, top, right, bottom [px]
  double height_m = 0.0;
  double width_m = 0.0;
  double length_m = 0.0;
  Eigen::Vector3d location_rect = Eigen::Vector3d::Zero();  // bottom centre, rect frame [m]
  double rotation_y_rad = 0.0;  // yaw about the rect y axis
  double score = 0.0;           // detections only (optional 16th / 18th column)

  bool IsDontCare() const { return type == "DontCare"; }
  // True when the line carries a usable 3D box (DontCare lines hold -1000 dimensions).
  bool HasBox3d() const { return height_m > 0.0 && width_m > 0.0 && length_m > 0.0; }
};

// Reads object labels: `type truncated occluded alpha x1 y1 x2 y2 h w l x y z rotation_y [score]`.
// Errors: NOT_FOUND for a missing file; INVALID_ARGUMENT (DATA_LOSS for a cut last line) naming
// line and byte offset.
StatusOr<std::vector<KittiObjectLabel>> ReadKittiObjectLabels(const std::string& path);
StatusOr<std::vector<KittiObjectLabel>> ParseKittiObjectLabels(std::string_view content,
                                                              const std::string& name);

// Reads tracking labels: `frame track_id type` then the object columns. Errors as above.
StatusOr<std::vector<KittiObjectLabel>> ReadKittiTrackingLabels(const std::string& path);
StatusOr<std::vector<KittiObjectLabel>> ParseKittiTrackingLabels(std::string_view content,
                                                                const std::string& name);

// The labels of one tracking frame, in file order.
std::vector<KittiObjectLabel> LabelsOfFrame(const std::vector<KittiObjectLabel>& labels, int frame);

// A box in the Velodyne frame: centre [m], yaw about z [rad] (= -rotation_y - π/2), sizes [m].
struct BoxVelo {
  Eigen::Vector3d center_velo = Eigen::Vector3d::Zero();
  double yaw_rad = 0.0;
  double length_m = 0.0;
  double width_m = 0.0;
  double height_m = 0.0;
};

// The box centre in rect (bottom centre raised by h/2: y - h/2, y points down).
Eigen::Vector3d BoxCenterRect(const KittiObjectLabel& label);
BoxVelo BoxToVelodyne(const KittiObjectLabel& label, const KittiCalib& calib);

// Point-in-box tests. `grow_m` is added to the box length and width (grow_m / 2 on each side,
// horizontally only, never to the height), as the thesis enlarges the labels "by 0.4 m" (ch. 4.4.4).
class BoxPointTester {
 public:
  BoxPointTester(const KittiObjectLabel& label, const KittiCalib& calib, double grow_m = 0.0);
  bool Contains(const Eigen::Vector3d& point_velo) const;

 private:
  Eigen::Matrix<double, 3, 4> T_box_velo_;  // velo -> box-local (x length, y down, z width)
  double half_length_m_;
  double half_width_m_;
  double height_m_;
};

bool PointInBox(const Eigen::Vector3d& point_velo, const KittiObjectLabel& label,
                const KittiCalib& calib, double grow_m = 0.0);

// Per point of `scan` (Velodyne frame) the index into `boxes` of the first box holding it, or -1.
// DontCare boxes and lines without a 3D box are skipped.
std::vector<int> LabelPointsWithBoxes(const Scan& scan, const std::vector<KittiObjectLabel>& boxes,
                                      const KittiCalib& calib, double grow_m = 0.0);

inline constexpr int kKittiImageWidthPx = 1242;
inline constexpr int kKittiImageHeightPx = 375;

// True when `point_velo` projects with P2 into the image [0, w) x [0, h) and lies in front of the
// camera. Points outside are outside the labelled area (KITTI labels the front camera view only).
bool InCameraFov(const Eigen::Vector3d& point_velo, const KittiCalib& calib,
                 int image_w = kKittiImageWidthPx, int image_h = kKittiImageHeightPx);

// Pixel of `point_velo` in image 2, or false when it is behind the camera.
bool ProjectToImage2(const Eigen::Vector3d& point_velo, const KittiCalib& calib, double* u_px,
                     double* v_px);

// Moving / parked state of one track, from the world-frame positions of its box centre.
struct TrackMotion {
  int track_id = -1;
  std::string type;
  int first_frame = -1;
  int last_frame = -1;
  size_t num_observations = 0;  // labelled frames that have a pose
  double duration_s = 0.0;      // from the first to the last observation
  double speed_mps = 0.0;       // robust horizontal speed (see ClassifyTracks)
  double max_displacement_m = 0.0;  // largest horizontal distance from the first centre
  bool moving = false;
};

struct TrackClassifierOptions {
  double moving_speed_mps = 0.5;  // parked label/pose jitter stays at or below ~0.2 m/s
  double window_s = 1.0;          // displacement measured over at least this time span
  double frame_period_s = 0.1;    // used when no frame times are given (KITTI: 10 Hz)
};

// Classifies every track of `tracking_labels` (DontCare skipped). `T_world_velo[f]` is the pose of
// the Velodyne at frame f in any fixed world frame; `frame_times_s[f]` its time (empty: f times
// the frame period). Frames beyond the poses are ignored. The speed is the median, over the
// observations, of the horizontal displacement to the first observation at least `window_s`
// later divided by the time between them; a track shorter than `window_s` uses its first and
// last observation. This keeps per-frame label jitter out of the estimate.
std::map<int, TrackMotion> ClassifyTracks(const std::vector<KittiObjectLabel>& tracking_labels,
                                          const KittiCalib& calib,
                                          const std::vector<Transform3d>& T_world_velo,
                                          const std::vector<double>& frame_times_s = {},
                                          const TrackClassifierOptions& options = {});

// True for the object types that can move: Car, Van, Truck, Pedestrian, Person_sitting,
// Cyclist, Tram, Misc.
bool IsMovableKittiType(std::string_view type);

// Per-point dynamic labels of one frame.
struct FrameDynamicLabels {
  std::vector<DynamicType> type;         // kMoving / kMovable in boxes, kStatic elsewhere
  std::vector<int> box_index;            // index into the frame's labels, or -1
  std::vector<uint8_t> ignore;           // 1: inside a DontCare region (its 2D box in image 2)
  std::vector<uint8_t> in_camera_fov;    // 1: inside image 2 (the labelled area)
};

// Labels the points of one tracking frame: in the box of a moving track -> kMoving; in the box
// of a parked track of a movable type (or of a track missing from `tracks`) -> kMovable; else
// kStatic. Points projecting into a DontCare 2D box get `ignore` (DontCare has no 3D box).
FrameDynamicLabels LabelTrackingFrame(const Scan& scan,
                                      const std::vector<KittiObjectLabel>& frame_labels,
                                      const KittiCalib& calib,
                                      const std::map<int, TrackMotion>& tracks,
                                      double grow_m = 0.0);

}  // namespace mapserver::readers
