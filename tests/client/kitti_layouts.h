// Test inputs laid out as other KITTI deliveries, made from the real kitti-tracking-0000 files
// under other names (issue 21). Header-only: used by the client and the integration tests.
#pragma once

#include <gtest/gtest.h>

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <optional>
#include <string>

#include "readers/kitti_tracking.h"
#include "readers/kitti_velodyne.h"
#include "tests/testdata/testdata.h"

namespace mapserver::testdata {

// `day`/2011_09_26_drive_0005_sync, a KITTI raw drive as published: tracking frames
// first..first+count-1 as velodyne_points/data/%010d.bin, the OXTS folder linked as oxts/, and
// T_velo_imu (the tracking calibration's Tr_imu_to_velo, or `T_velo_imu` when given) written as
// R and T at full precision in `day`/calib_imu_to_velo.txt. Returns the drive folder.
inline std::string MakeKittiRawDrive(const std::string& day, int first, int count,
                                     const std::optional<Eigen::Matrix4d>& T_velo_imu = std::nullopt) {
  namespace fs = std::filesystem;
  const std::string tracking = DataPath("kitti-tracking-0000");
  auto seq = readers::OpenKittiTrackingSequence(tracking);
  EXPECT_TRUE(seq.ok()) << seq.status().ToString();
  const std::string drive = day + "/2011_09_26_drive_0005_sync";
  fs::create_directories(drive + "/velodyne_points/data");
  for (int f = first; f < first + count; ++f) {
    auto scan = seq->ReadScan(f);
    EXPECT_TRUE(scan.ok()) << scan.status().ToString();
    char name[32];
    std::snprintf(name, sizeof name, "%010d.bin", f);
    EXPECT_TRUE(readers::WriteKittiVelodyneBin(drive + "/velodyne_points/data/" + name, *scan).ok());
  }
  fs::create_directory_symlink(fs::absolute(tracking + "/oxts_2011_09_26_drive_0005"), drive + "/oxts");
  std::ofstream calib(day + "/calib_imu_to_velo.txt");
  const Eigen::Matrix4d m = T_velo_imu ? *T_velo_imu : seq->calib.T_velo_imu->matrix();
  calib << "calib_time: 25-May-2012 16:47:16\nR:";
  char v[40];
  for (int r = 0; r < 3; ++r) {
    for (int c = 0; c < 3; ++c) calib << (std::snprintf(v, sizeof v, " %.17g", m(r, c)), v);
  }
  calib << "\nT:";
  for (int r = 0; r < 3; ++r) calib << (std::snprintf(v, sizeof v, " %.17g", m(r, 3)), v);
  calib << "\n";
  return drive;
}

}  // namespace mapserver::testdata
