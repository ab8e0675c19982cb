// Motion compensation of a LiDAR sweep (issue 20): a spinning LiDAR takes a sweep over its
// period while the robot moves, so a scan given in the sensor frame at one time is bent by the
// motion (tens of centimetres at 30 m while turning at 7 deg/s). Each point is moved to where
// it would have been seen from the sensor at the scan's time, from its time within the sweep and
// the sensor's motion over one period (constant velocity).
//
// Point times come from the azimuth: the sweep turns counter-clockwise seen from above, starts
// and ends behind the sensor (azimuth +-180 deg) and faces forward (+x) at the scan's time,
// halfway: what KITTI's Velodyne recordings fit best (on kitti-tracking-0000 while turning, a
// scan compensated so fits the map of the others at the true poses with 0.66 of its points,
// 0.56 compensated the other way round and 0.60 not at all; `mapeval localize`). Frame: the
// sensor's, at the scan's time.
// Thread-safety: pure function.
#pragma once

#include <vector>

#include "common/pose.h"
#include "common/scan.h"

namespace mapserver::registration {

// The time of a point within the sweep, as a fraction of the period relative to the scan's
// time: -0.5 (just right of behind) .. 0 (ahead) .. +0.5 (just left of behind).
double SweepFraction(double x, double y);

// `points_sensor` with each point p moved to T(s) p, where s is SweepFraction(p) and T(s) the
// sensor's pose at s relative to the scan's time: `motion_per_period` (the sensor's motion over
// one period: its pose one period later in this one's frame) scaled by s (rotation by the slerp,
// translation linearly).
// `motion` scaled by `factor` (rotation by the slerp, translation linearly; a negative factor
// runs it backwards): the motion over another time at the same velocity.
Transform3d ScaledMotion(const Transform3d& motion, double factor);

std::vector<PointXYZI> Deskew(const std::vector<PointXYZI>& points_sensor, const Transform3d& motion_per_period);

}  // namespace mapserver::registration
