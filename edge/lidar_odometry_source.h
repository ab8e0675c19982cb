// A replay source whose odometry comes from the scans themselves (`mapctl replay
// --lidar-odometry`, issue 20): for folders of scans without usable odometry (a KITTI odometry
// folder without poses.txt, a PCD folder, a bag without odometry). Each frame's T_odom_base is
// T_base_sensor · T_odom_sensor · T_base_sensor^-1 with T_odom_sensor from
// registration::LidarOdometry (odom = the base at the first frame); everything else is the
// wrapped source's (provided poses stay as they are).
// Frames are registered in order: reading frame i registers every frame up to it (once; the
// poses are kept), so the first read of a late frame takes as long as the frames before it.
// Thread-safety: as ReplaySource (one reader at a time).
#pragma once

#include <memory>

#include "client/replay_source.h"

namespace mapserver::edge {

// Errors of the returned source's reads: the wrapped source's; FAILED_PRECONDITION naming the
// frame when a scan does not register (registration::LidarOdometry::Add).
std::unique_ptr<client::ReplaySource> WithLidarOdometry(std::unique_ptr<client::ReplaySource> source);

}  // namespace mapserver::edge
