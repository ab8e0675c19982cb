// A KITTI tracking sequence as laid out in `kitti-tracking-0000/` of the shared data:
// `pcd/NNNNNNNNNN.pcd[.xz]` scans, `calib/SSSS.txt`, `label_02/SSSS.txt`, and an OXTS folder
// `oxts*/` (timestamps.txt + data/). One struct gives scans, poses, calibration and labels.
//
// Dataset quirk handled here (and not in the generic PCD reader): every PCD of that folder ends
// with a spurious (0, 0, 0, 0) point from the bin->pcd conversion, which the scan readers below
// drop. The zero padding after the data is ignored by the PCD reader itself.
// Frames: `velo` (scans), `world` = the IMU frame of the FIRST OXTS record (x forward, y left,
// z up at that time [m]).
// Thread-safety: plain value type; reading scans does not modify it.
#pragma once

#include <string>
#include <vector>

#include "readers/kitti_boxes.h"
#include "readers/kitti_calib.h"
#include "readers/kitti_oxts.h"
#include "common/pose.h"
#include "common/scan.h"
#include "common/status.h"

namespace mapserver::readers {

// Removes the last point when it is exactly (0, 0, 0, 0) (and its ring entry). Returns whether it
// did.
bool DropTrailingZeroPoint(Scan* scan);

// Reads one kitti-tracking PCD (`.pcd` or `.pcd.xz`) and drops the spurious last point.
// Errors: those of ReadPcd.
StatusOr<Scan> ReadKittiTrackingScan(const std::string& path);

struct KittiTrackingSequence {
  std::string root;
  std::string sequence;          // e.g. "0000"; a raw drive: its folder name
  // A KITTI raw drive as published (OpenKittiRawDrive): scans in velodyne_points/data/*.bin.
  bool raw_layout = false;
  // Whether the sequence has track labels (label_02/SSSS.txt); without, `labels` is empty.
  bool has_labels = false;
  std::vector<int> scan_frames;  // frames that have a PCD, ascending
  KittiCalib calib;
  std::vector<OxtsRecord> oxts;  // one per frame of the drive
  std::vector<double> timestamps_s;       // per frame, seconds since the epoch (UTC)
  std::vector<Transform3d> T_world_velo;  // per frame, world = IMU frame of OXTS record 0
  std::vector<KittiObjectLabel> labels;   // all frames

  // `root/pcd/%010d.pcd.xz`, or `.pcd` when only that exists; a raw drive's
  // `root/velodyne_points/data/%010d.bin`.
  std::string ScanPath(int frame) const;
  // The scan of `frame` with the quirk removed; timestamp from OXTS; sensor_id "velodyne".
  // Errors: NOT_FOUND for a frame without a PCD; those of ReadPcd.
  StatusOr<Scan> ReadScan(int frame) const;
  // Pose of the Velodyne at frame `b` in the Velodyne frame at frame `a`.
  Transform3d T_velo_a_velo_b(int a, int b) const;
};

// Opens a sequence folder: lists `pcd/`, reads calib (must have Tr_imu_to_velo), labels (when
// label_02/SSSS.txt exists) and the OXTS folder (the one subfolder whose name starts with
// "oxts"). Errors: NOT_FOUND for missing parts; INVALID_ARGUMENT when the calibration lacks
// Tr_imu_to_velo; those of the readers.
StatusOr<KittiTrackingSequence> OpenKittiTrackingSequence(const std::string& root,
                                                          const std::string& sequence = "0000");

// Opens a KITTI raw drive as published (`2011_09_26/2011_09_26_drive_0005_sync/`):
// `velodyne_points/data/NNNNNNNNNN.bin`, `oxts/` (timestamps.txt + data/) and the day's
// `calib_imu_to_velo.txt` (keys R: 9 numbers, T: 3) in the drive folder or its parent. No
// labels. Errors: NOT_FOUND naming what is missing; those of the readers.
StatusOr<KittiTrackingSequence> OpenKittiRawDrive(const std::string& root);

// A raw drive when `root`/velodyne_points/data exists, else a tracking folder (its one
// calib/*.txt names the sequence; "0000" otherwise).
StatusOr<KittiTrackingSequence> OpenKittiDrive(const std::string& root);

}  // namespace mapserver::readers
